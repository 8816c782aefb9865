"""The runtime: the only package that touches Zenoh (DESIGN.md §3).

Import submodules explicitly. ``clock`` and ``ratelog`` are plain Python and may be used
by cores; ``session``, ``bus``, ``liveliness``, ``health``, ``node`` and the CLI tools
import zenoh.
"""
