# SPDX-License-Identifier: Apache-2.0
"""Attribute values and how they are authored: the lazy ``pxr`` import, one :class:`Sample`
per (prim, attribute) and time, its Vt/Gf conversion (done once: Vt arrays share the numpy
buffer, so a chunk and a per-frame layer hold one copy) and its authoring into an Sdf layer as
a default or a time sample."""

from __future__ import annotations

import numpy as np

from .. import _validate


def pxr():
    """The pxr modules, or an ImportError that says how to get them."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    except ImportError as err:
        raise ImportError(
            "USD output needs usd-core (the `pxr` module): pip install usd-core"
        ) from err
    return Gf, Sdf, Usd, UsdGeom, Vt



def extent(points: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
    """Axis-aligned bounds of spheres at ``points`` [units]; USD's empty range when no points."""
    if len(points) == 0:
        big = np.finfo(np.float32).max
        return np.array([[big, big, big], [-big, -big, -big]], dtype=np.float32)
    lo, hi = _validate.column_bounds(np.asarray(points, dtype=np.float32), np.asarray(radius, dtype=np.float32))
    return np.stack([lo, hi])



class Sample:
    """One attribute value to author: prim path, attribute name, Sdf type name, numpy value."""

    __slots__ = ("prim", "name", "type", "value", "nbytes", "_vt")

    def __init__(self, prim: str, name: str, type_name: str, value):
        self.prim, self.name, self.type, self.value = prim, name, type_name, value
        self.nbytes = int(getattr(value, "nbytes", 64))
        self._vt = None

    @property
    def vt(self):
        """The value as a Vt/Gf object, converted once (Vt arrays share their buffer, so the
        chunk and the per-frame layer hold one copy)."""
        if self._vt is None:
            self._vt = to_vt(self.type, self.value)
        return self._vt

    @property
    def key(self) -> str:
        return f"{self.prim}.{self.name}"


def to_vt(type_name: str, value):
    Gf, Sdf, Usd, UsdGeom, Vt = pxr()
    if type_name in ("point3f[]", "vector3f[]", "normal3f[]", "float3[]"):
        return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(value, dtype=np.float32).reshape(-1, 3))
    if type_name == "float[]":
        return Vt.FloatArray.FromNumpy(np.ascontiguousarray(value, dtype=np.float32))
    if type_name == "int[]":
        return Vt.IntArray.FromNumpy(np.ascontiguousarray(value, dtype=np.int32))
    if type_name == "int64[]":
        return Vt.Int64Array.FromNumpy(np.ascontiguousarray(value, dtype=np.int64))
    if type_name == "float3":
        return Gf.Vec3f(*np.asarray(value, dtype=np.float32).reshape(3).tolist())
    if type_name == "matrix4d":
        return Gf.Matrix4d(np.asarray(value, dtype=np.float64).tolist())
    raise AssertionError(type_name)


def attribute_spec(layer, prim_path: str, name: str, type_name: str):
    Gf, Sdf, Usd, UsdGeom, Vt = pxr()
    path = Sdf.Path(prim_path).AppendProperty(name)
    spec = layer.GetAttributeAtPath(path)
    if spec is None:
        prim = layer.GetPrimAtPath(prim_path) or Sdf.CreatePrimInLayer(layer, prim_path)
        spec = Sdf.AttributeSpec(prim, name, Sdf.ValueTypeNames.Find(type_name))
    return spec


def author(layer, samples: list[Sample], time: float | None) -> None:
    """Write ``samples`` into ``layer`` as defaults (``time`` None) or time samples."""
    for s in samples:
        spec = attribute_spec(layer, s.prim, s.name, s.type)
        if time is None:
            spec.default = s.vt
        else:
            layer.SetTimeSample(spec.path, float(time), s.vt)

