"""Where a named file is: the user's path, else the file shipped with the package.

One rule for every file the stack opens by name (configs, stacks, vehicles, profiles,
trajectories, Zenoh configs):

1. a path that exists (absolute, or relative to the current directory) is used as given:
   user files are always given by path and win;
2. otherwise a relative path ``deploy/...`` (after normalising ``..``, so
   ``deploy/stacks/../mpc.toml`` is ``deploy/mpc.toml``) names the copy shipped as package
   data of the ``deploy`` package, found through importlib.resources. This is what makes an
   installed wheel (or a container image) work from any directory;
3. anything else is returned unchanged, so the caller's "no such file" error names the path
   the user wrote.

Nothing here depends on the current directory being the source tree.
"""
from __future__ import annotations

import os
from importlib import resources
from pathlib import Path, PurePosixPath

#: the package that ships the files under deploy/ (deploy/__init__.py)
DATA_PACKAGE = "deploy"


def shipped(relative: str) -> Path | None:
    """The installed copy of ``deploy/<relative>``, or None when the package has none.

    Only a file on the file system counts (a wheel installs one; a zipped package would not
    give a path that zenoh or a subprocess could open)."""
    try:
        root = resources.files(DATA_PACKAGE)
    except ModuleNotFoundError:
        return None
    target = root.joinpath(*PurePosixPath(relative).parts)
    return target if isinstance(target, Path) and target.exists() else None


def resolve(path: str | Path) -> Path:
    """The file ``path`` names, by the module's rule (an existing path wins)."""
    given = Path(path).expanduser()
    if given.is_absolute() or given.exists():
        return given
    parts = PurePosixPath(os.path.normpath(given.as_posix())).parts
    if len(parts) < 2 or parts[0] != DATA_PACKAGE:
        return given
    return shipped("/".join(parts[1:])) or given
