# SPDX-License-Identifier: Apache-2.0
"""One assembly path: an example's description and a scene file naming its builder assemble
the same shot; errors name the scene file's table only when there is a file."""

import numpy as np
import pytest

from skelsph_warp import api
from skelsph_warp.assembly import AssembledShot, ShotDescription, assemble, assemble_scene
from skelsph_warp.builders import box_scene
from skelsph_warp.config import SceneFileError, load_scene
from skelsph_warp.examples import ControlledExample, path_following_scene

SMALL_PATH = {"dx": 0.08, "duration": 0.5, "nodes": 8}


def test_example_and_scene_file_assemble_the_same_shot(device):
    ex = path_following_scene(**SMALL_PATH)
    assert isinstance(ex, ControlledExample) and isinstance(ex, ShotDescription)
    sim, control = ex.build(device)
    ex.run(sim, frames=4)

    run = api.build({"name": "p", "scene": {"builder": "path_following", **SMALL_PATH}}, device=device)
    assert isinstance(run.shot, AssembledShot) and run.sim is run.shot.sim
    assert run.fps == ex.fps == 24.0 and run.frames_default == ex.frames == 13  # 0.5 s at 24 fps: frames 0-12
    list(run.frames(5))  # frame 0 is the initial state, then four frame intervals
    assert run.control.stiffness == control.stiffness
    assert run.sim.n == sim.n > 0
    np.testing.assert_array_equal(run.sim.positions(), sim.positions())  # (a stiffness of 300 differs by 4e-5 m)
    np.testing.assert_array_equal(run.sim.velocities(), sim.velocities())
    with pytest.raises(ValueError, match="no guide mesh on a key-framed skeleton"):
        run.guide_mesh_transform(0.0)  # a path's skeleton stands still


def test_errors_name_the_table_only_for_a_scene_file():
    scene = box_scene(hi=(0.04, 0.04), dx=0.01)
    with pytest.raises(ValueError, match="^alpha:") as plain:
        assemble(scene, "cpu", adaptive={"mode": "all", "alpha": 5.0})
    assert not isinstance(plain.value, SceneFileError)
    with pytest.raises(SceneFileError, match=r"^shot\.toml: adaptive\.alpha:"):
        assemble(scene, "cpu", adaptive={"mode": "all", "alpha": 5.0}, where="shot.toml")
    shot = assemble(scene, "cpu", adaptive={"mode": "none"})
    assert shot.smoothing is None and shot.control is None and shot.sim.n == 16
    assert (shot.fps, shot.frames) == (24.0, 48)  # a bare Scene: the default timing


def test_description_of_a_scene_and_of_other_things():
    scene = box_scene(hi=(0.04, 0.04), dx=0.01, name="tank")
    d = ShotDescription.of(scene)
    assert (d.name, d.scene, d.params, d.skeleton, d.control, d.emitters) == ("tank", scene, None, None, {}, [])
    assert ShotDescription.of(d) is d
    with pytest.raises(TypeError, match="Scene or a ShotDescription"):
        ShotDescription.of({"dx": 0.01})
    for bad, words in (({"scene": 42}, "^scene: expected"), ({"control": {"stiffness": 1.0}}, "^control: .*skeleton"),
                       ({"duration": -1.0}, "^duration:"), ({"frame_dt": 0.0}, "^frame_dt:"),
                       ({"capacity": 2.5}, "^capacity:")):
        with pytest.raises(ValueError, match=words):
            ShotDescription(**{"name": "x", "scene": scene, "params": None, "skeleton": None, "control": {}, **bad})
    with pytest.raises(ValueError, match="^config: expected a SceneConfig"):
        assemble_scene({"scene": {"builder": "box"}})
    config = load_scene({"name": "b", "scene": {"builder": "box", "hi": [0.04, 0.04], "dx": 0.01},
                         "output": {"end_time": 0.5, "fps": 10.0}})
    shot = assemble_scene(config, "cpu")
    assert (shot.fps, shot.frames, shot.device, shot.preview) == (10.0, 6, "cpu", None)


def test_lanes_with_adapted_lengths_name_the_fluid_key(tmp_path):
    """An explicit fluid.pair_lanes > 1 meets an [adaptive] mode: the error names the fluid key."""
    path = tmp_path / "lanes.toml"
    path.write_text('[scene]\nbuilder = "dam_break"\ndim = 2\ndx = 0.03\n[fluid]\npair_lanes = 4\n'
                    '[adaptive]\nmode = "all"\n')
    with pytest.raises(SceneFileError, match=r"lanes\.toml: fluid\.pair_lanes: 4 lanes"):
        assemble_scene(load_scene(path), "cpu", settle=False)
