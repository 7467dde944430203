# SPDX-License-Identifier: Apache-2.0
"""skelsph_warp: controllable SPH fluid animation on NVIDIA Warp.

The entry points are loaded on first use, so ``import skelsph_warp`` imports neither Warp nor
USD: ``skelsph_warp.build(scene, device=...)`` returns a :class:`~skelsph_warp.api.Run`
(``run.frames(n, fps)``, ``run.write_usd(path, frames)``); ``skelsph_warp.load_scene`` reads and
validates a scene file; the modules (``solver``, ``scene``, ``usd``, ...) are imported as usual.
"""

__version__ = "0.1.0"

_LAZY = {
    "build": "api",
    "Run": "api",
    "resolve_device": "api",
    "load_scene": "config",
    "scene_from_dict": "config",
    "builtin_scenes": "config",
    "SceneConfig": "config",
    "SceneFileError": "config",
    "read_frames": "usd",
    "UsdCacheWriter": "usd",
    "render_frame": "render",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
