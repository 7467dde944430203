# SPDX-License-Identifier: Apache-2.0
"""Benchmarks and tests read the library through its public API only: an AST scan of
``benchmarks/*.py`` and ``tests/*.py`` for private attributes (``obj._name``,
``getattr(obj, "_name")``, ``monkeypatch.setattr(obj, "_name", ...)``, ``from pkg.mod import
_name``) read on anything but the file's own ``self``/``cls``, so a refactor of the solver's
internals cannot break a benchmark or a test unseen (and a benchmark's numbers measure what the
library exposes). A test that must reach inside on purpose is named in :data:`TESTS_ALLOWED`
with its reason; benchmarks have no allow-list."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"
TESTS = ROOT / "tests"

#: test file -> (the private names it may read, why it must)
TESTS_ALLOWED = {
    "test_adaptive.py": ({"_node_h_max_dev", "_slot_h", "_need", "_needed", "_needed_count", "_rho_pilot"},
                         "white box of graph safety: moving node bounds are copied into the device array captured "
                         "graphs hold (an unchanged graph_epoch alone cannot show that); white box of mode skeletal's "
                         "masked pilot: its marks, the list of needed slots and the pilot densities have no public "
                         "reader, and the skeletal lengths alone would hide a missed slot"),
    "test_control_low_pass.py": ({"_coarse_keys"}, "white box of graph safety: the grid low pass keeps the table "
                                 "captured graphs hold"),
    "test_api.py": ({"_Filter"}, "unit test of the Warp log filter in the private module _warp_output, which "
                    "quiet_warp installs with no public handle"),
    "test_newcomer.py": ({"_draw"}, "spies on the renderer's frame painter for the colour range of every frame"),
    "test_surface_blocked.py": ({"_splat"}, "fault injection: each block's splat gets its own noise, as CUDA's float "
                                "atomics may give, to show the seam-plane copy keeps the mesh closed"),
    "test_sweep.py": ({"_connect", "_ray", "_wait", "_schedule", "_row", "_exclusive"},
                      "drives the sweep's scheduler and folder lock with a fake Ray: the suite has no Ray cluster"),
}


def _private(name) -> bool:
    return isinstance(name, str) and name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


_ATTRIBUTE_CALLS = ("getattr", "setattr", "hasattr", "delattr")


def private_reads(source: str) -> list[tuple[int, str, str]]:
    """(line, expression, private name) of every private attribute read on an object other than
    ``self``/``cls``, and of every private name imported from a module."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                found.append((node.lineno, ast.unparse(node), node.attr))
        elif isinstance(node, ast.Call) and len(node.args) >= 2:
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if (name in _ATTRIBUTE_CALLS and isinstance(node.args[1], ast.Constant)
                    and _private(node.args[1].value)):
                found.append((node.lineno, ast.unparse(node), node.args[1].value))
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "skelsph_warp":
            found += [(node.lineno, f"from {node.module} import {a.name}", a.name) for a in node.names
                      if _private(a.name) and not _is_module(node.module, a.name)]
    return sorted(found)


def _is_module(package: str, name: str) -> bool:
    """Whether ``package.name`` is a module of this checkout (``skelsph_warp.kernels`` is
    ``kernels/``): private helper modules are tested directly; the scan is for private members."""
    parts = package.split(".")[1:] + [name]
    path = ROOT.joinpath("kernels", *parts[1:]) if parts[0] == "kernels" else ROOT.joinpath("skelsph_warp", *parts)
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def offences(folder: Path, allowed: dict) -> list[str]:
    files = sorted(folder.glob("*.py"))
    assert files, f"no Python files found in {folder}"
    return [f"{path.name}:{line}: {expr}" for path in files for line, expr, name in private_reads(path.read_text())
            if name not in allowed.get(path.name, ((), ""))[0]]


def test_scan_finds_private_reads():
    src = ("sim._xh\nself._ok\ngetattr(sim, '_graphs', None)\nsim.public\nx.__class__\nf(run.sim._t_end)\n"
           "monkeypatch.setattr(sweep, '_wait', f)\nfrom skelsph_warp.solver import _y, z\nfrom . import ok\n"
           "from skelsph_warp import _warp_output\nfrom skelsph_warp.kernels import _z\n")
    assert [(line, name) for line, _, name in private_reads(src)] == [
        (1, "_xh"), (3, "_graphs"), (6, "_t_end"), (7, "_wait"), (8, "_y"), (11, "_z")]


def test_no_benchmark_reads_a_private_attribute():
    found = offences(BENCHMARKS, {})
    assert not found, ("benchmarks read private attributes (give the library a public property or method):\n"
                       + "\n".join(found))


def test_no_test_reads_a_private_attribute_unless_allowed():
    found = offences(TESTS, TESTS_ALLOWED)
    assert not found, ("tests read private attributes (use or give the library a public property or method, or "
                       "name the test in TESTS_ALLOWED with its reason):\n" + "\n".join(found))


def test_allow_list_is_short_and_still_needed():
    for name, (names, why) in TESTS_ALLOWED.items():
        assert why and len(names) <= 6, name
        used = {n for _, _, n in private_reads((TESTS / name).read_text())}
        assert names <= used, f"{name}: TESTS_ALLOWED names {sorted(names - used)}, which it no longer reads"
