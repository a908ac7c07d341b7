"""The preamble of every script the Blender import tests run inside Blender (this module holds
no tests). Debian's Blender 3.4 needs two shims in its own Python, patched in the script and
never on disk: its BVH importer opens files with mode 'rU' (invalid in Python 3.11) and its glTF
importer uses `numpy.bool` (removed in numpy 1.24). After it, `_open` is the real `open`."""

BLENDER_PREAMBLE = r'''
import builtins, json, sys
_open = builtins.open
def _open_without_u(file, mode="r", *args, **kwargs):
    return _open(file, mode.replace("U", ""), *args, **kwargs)
builtins.open = _open_without_u
import bpy
try:
    import numpy
    if not hasattr(numpy, "bool"):
        numpy.bool = bool
except ImportError:
    pass
'''
