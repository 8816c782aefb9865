# pre-commit hooks: the same ruff and mypy as `make lint`, run from the project's .venv
# (`make install` creates it; no hook repositories are fetched). Enable with
#   .venv/bin/pip install pre-commit && .venv/bin/pre-commit install
# Rules live in pyproject.toml ([tool.ruff], [tool.mypy]).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy
        # the whole tree at once (the files listed in [tool.mypy]): a change in one module can
        # break a caller in another, which a per-file run would not see
        entry: .venv/bin/mypy
        language: system
        types: [python]
        pass_filenames: false
