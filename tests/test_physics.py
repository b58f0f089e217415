"""Physics validation (issue 7): replay a real PR2 plan with an elastic ring in MuJoCo.

CI-sized: the session PR2 plan (tests/conftest.py pr2_plan_dir), replayed 5x faster
than planned with 0.5 s of settling (a few seconds of simulation each).
"""

import json
import os
import shutil

import numpy as np
import pytest

import chompjax  # noqa: F401
from chompjax import physics
from chompjax import ring_energy as re

# the tests sharing the session's pr2-paper plan run on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("pr2_plan")

SPEED = 5.0       # replay speed of the checks that do not judge the insertion (CI time)
# the insertion is judged at the paper's pace, 3 s per step (sec. 7: n = 300 at dt = 0.01),
# as the shipped plans are executed; the CI plan has n = 100, 1 s per step at its own speed
REAL_TIME = 1 / 3
SETTLE = 0.5


@pytest.fixture(scope="module")
def plan_dir(pr2_plan_dir, tmp_path_factory):
    """A private copy of the session's PR2 plan folder (tests/conftest.py)."""
    tmp = str(tmp_path_factory.mktemp("physics") / "plan")
    shutil.copytree(pr2_plan_dir, tmp)
    return tmp


@pytest.fixture(scope="module")
def pr2_validation(plan_dir):
    # at 5x the plan's speed the ring's dynamics differ (with the backtrack optimiser's
    # pr2-paper plan the ring flew off at 5x and was inserted at 1x, measured); at the
    # paper's pace the replay is quasi-static, as the ring model is (test_stretch_agrees...)
    return physics.validate(plan_dir, realtime_factor=REAL_TIME, settle_s=SETTLE)


def _lifted_copy(src, dst, dz=0.1):
    """A bad plan: every grasp point 0.1 m higher, so the ring never reaches the cylinder's
    side and is released above it."""
    shutil.copytree(src, dst)
    path = os.path.join(dst, "trajectory.npz")
    with np.load(path) as z:
        arr = {k: z[k] for k in z.files}
    for k in ("gl_in", "gl_out", "gr_in", "gr_out"):
        arr[k] = arr[k] + np.array([0.0, 0.0, dz])
    np.savez(path, **arr)
    return dst


def test_validation_report_written(plan_dir, pr2_validation):
    v = pr2_validation
    with open(os.path.join(plan_dir, "validation.json"), encoding="utf-8") as f:
        on_disk = json.load(f)
    assert on_disk["inserted_physics"] == v["inserted_physics"]
    assert os.path.getsize(os.path.join(plan_dir, "validation.png")) > 1000
    for key in ("inserted_physics", "criteria", "max_strain", "per_step", "stretch_model",
                "contact", "grip", "simulation", "series"):
        assert key in v
    sim = v["simulation"]
    assert sim["integrator"] == "implicitfast" and sim["solver"] == "Newton"
    assert sim["realtime_factor"] == REAL_TIME and sim["sim_s_per_wall_s"] > 0
    n = len(v["series"]["t_plan_s"])
    assert n == len(v["series"]["stretch_sim_m"]) == len(v["series"]["x_d_pred_m"])
    assert np.all(np.isfinite(v["series"]["perimeter_m"]))
    # the grippers hold their pieces: slip well below the gripper width
    assert not v["grip"]["slipped"]
    assert v["grip"]["max_slip_m"] < 0.5 * 0.02      # half the gripper width g_w
    # the tolerance check is stated and, where exceeded, located
    sm = v["stretch_model"]
    assert "tolerance" in sm
    assert sm["within_tolerance"] or sm["exceeded_at_plan_s"]
    print(physics.summary(v))


def test_pr2_plan_inserted_in_physics(pr2_validation):
    """The planner catches s_in behind the cylinder before advancing (chompjax.task), so
    the ring ends up round the cylinder: it winds once round the axis, below the top and
    above the bottom, in contact, and it stays there while settling."""
    v = pr2_validation
    print(physics.summary(v))
    c = v["criteria"]
    assert v["planner_inserted"]
    assert v["inserted_physics"]
    assert abs(c["winding_number"]) == 1 and c["all_below_top"] and c["all_above_bottom"]
    assert not c["flew_off"]
    assert v["contact"]["in_contact_final"]
    # released onto a cylinder larger than the ring: still stretched round it at the end
    assert c["final_strain"] > 0.0
    assert c["final_max_vertex_speed_m_s"] < 0.05


def test_prediction_is_the_plans_x_d_with_its_ring_state(plan_dir, pr2_validation):
    """The physics check's prediction uses the plan's ring state (the catch): it is the
    plan's own x_d, and the tolerance is the stated one (10 mm + 15 % |x_d|)."""
    v = pr2_validation
    with np.load(os.path.join(plan_dir, "trajectory.npz")) as z:
        caught, x_plan = z["ring_in_caught"], z["x_d"]
    assert caught.any(), "the plan never caught the ring"
    n = len(v["series"]["x_d_pred_m"])
    np.testing.assert_allclose(v["series"]["x_d_pred_m"], x_plan[:n], atol=1e-9)
    pred = np.asarray(v["series"]["x_d_pred_m"])
    tol = physics.STRETCH_TOL_ABS + physics.STRETCH_TOL_REL * np.abs(pred)
    np.testing.assert_allclose(v["series"]["tolerance_m"], tol)
    assert np.asarray(v["series"]["taut"])[caught[:n]].sum() > 50   # the caught part


def test_stretch_agrees_with_x_d_in_every_step(pr2_validation):
    """The simulated stretch agrees with x_d (the firm-grasp model the plan was made with)
    within the stated tolerance (10 mm + 15 % |x_d|) at every taut sample of every step,
    including the stretched last steps, where s_out hangs slack in front and s_in carries
    the stretch.

    The CI plan has n = 100 waypoints, 1 s per step at dt = 0.01; played at the paper's
    3 s per step (``REAL_TIME``) the replay is quasi-static as the model is. Measured: at
    1 s per step the error reaches 17.2 mm early in step 9 (tolerance there about 16 mm),
    as s_out comes off the top face; at 2 s per step 15.8 mm, 1.3 mm over it; at 3 s per
    step 12.7-13.7 mm, within tolerance everywhere, as the n = 300 plan at its own pace
    (12.6 mm)."""
    v = pr2_validation
    sim = np.asarray(v["series"]["stretch_sim_m"])
    pred = np.asarray(v["series"]["x_d_pred_m"])
    taut = np.asarray(v["series"]["taut"])
    tol = np.asarray(v["series"]["tolerance_m"])
    bad = taut & (np.abs(sim - np.maximum(pred, 0.0)) > tol)
    t_bad = np.asarray(v["series"]["t_plan_s"])[bad]
    assert not bad.any(), f"over the tolerance at plan t = {t_bad}"
    for p in v["per_step"]:
        assert p["within_tolerance"], p
        assert p["taut_samples"] == 0 or p["max_excess_over_tolerance_m"] <= 0.0, p
    assert v["stretch_model"]["within_tolerance"]


@pytest.mark.parametrize("ring", ["silicone", "rubber-band"])
def test_replay_other_rings(plan_dir, ring):
    v = physics.validate(plan_dir, ring, realtime_factor=SPEED, settle_s=SETTLE)
    print(physics.summary(v))
    assert v["ring"]["name"] == ring
    assert os.path.isfile(os.path.join(plan_dir, f"validation-{ring}.json"))
    # the small rings are stretched by a plan made for the 99.8 mm ring
    assert v["max_strain"] > 0.2
    assert np.isfinite(v["max_strain"])


def test_lifted_plan_not_inserted(plan_dir, tmp_path):
    bad = _lifted_copy(plan_dir, str(tmp_path / "lifted"))
    v = physics.validate(bad, realtime_factor=SPEED, settle_s=SETTLE, write=False)
    print(physics.summary(v))
    assert not v["inserted_physics"]


def test_released_before_the_catch_not_inserted(plan_dir, tmp_path):
    """A bad plan: the real plan cut off after its first two steps, so the ring is released
    still held above and behind the cylinder, before s_in was lowered behind it."""
    bad = str(tmp_path / "early")
    shutil.copytree(plan_dir, bad)
    path = os.path.join(bad, "trajectory.npz")
    with np.load(path) as z:
        arr = {k: z[k] for k in z.files}
    keep = arr["step"] <= 2
    assert 0 < keep.sum() < len(keep)
    for k, a in arr.items():
        if np.ndim(a) and len(a) == len(keep):
            arr[k] = a[keep]
    np.savez(path, **arr)
    v = physics.validate(bad, realtime_factor=SPEED, settle_s=SETTLE, write=False)
    print(physics.summary(v))
    assert not v["inserted_physics"]
    assert v["criteria"]["winding_number"] == 0


def test_winding_number():
    a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring = np.stack([0.06 * np.cos(a), 0.06 * np.sin(a), -0.01 + 0 * a], 1)
    assert physics.winding_number(ring) == 1
    assert physics.winding_number(ring[::-1]) == -1
    assert physics.winding_number(ring + np.array([0.2, 0.0, 0.0])) == 0


def test_bad_input(tmp_path, plan_dir):
    with pytest.raises(FileNotFoundError):
        physics.validate(str(tmp_path / "nowhere"))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="not a chompjax plan"):
        physics.validate(str(empty))
    with pytest.raises(ValueError, match="unknown ring"):
        physics.validate(plan_dir, "no-such-ring")
    bad = tmp_path / "ring.toml"
    bad.write_text("[ring]\npreset = 'nitrile'\nthickness = -0.001\n")
    with pytest.raises(ValueError, match="thickness"):
        physics.validate(plan_dir, str(bad))
    bad.write_text("[ring]\npreset = 'nitrile'\nyoungs_modulus = 0\n")
    with pytest.raises(ValueError, match="youngs_modulus"):
        physics.validate(plan_dir, str(bad))
    with pytest.raises(FileNotFoundError):
        physics.validate(plan_dir, str(tmp_path / "missing.toml"))
    with pytest.raises(ValueError, match="realtime_factor"):
        physics.validate(plan_dir, realtime_factor=0)
    assert physics.main_validate(str(tmp_path / "nowhere")) == 2


def test_ring_file(tmp_path):
    f = tmp_path / "ring.toml"
    f.write_text("[ring]\npreset = 'silicone'\nd_ring = 0.06\n")
    r = physics.resolve_ring(str(f))
    assert float(r.d_ring) == pytest.approx(0.06)
    assert physics.resolve_ring("rubber-band") is re.RINGS["rubber-band"]


def test_sliding_grasp_model_has_eyelets_and_no_grip_constraints():
    ring = re.RINGS["pr2-paper"]
    rm = physics.build_model(ring, 0.05, 0.2, (0, 0, -9.81), grasp="sliding")
    assert rm.model.neq == 0 and rm.model.nmocap == 2
    assert len(rm.eyelet_geoms) == 2 * physics.EYELET_SEGMENTS
    assert rm.eyelet_radius == pytest.approx(physics.eyelet_radius(0.003))
    firm = physics.build_model(ring, 0.05, 0.2, (0, 0, -9.81))
    assert firm.model.neq == 2 * len(firm.hold_left) and firm.eyelet_geoms == ()
    with pytest.raises(ValueError, match=r"one of \('firm', 'sliding'\), got 'glued'"):
        physics.build_model(ring, 0.05, 0.2, (0, 0, -9.81), grasp="glued")


def test_eyelet_quaternions_turn_x_onto_the_strand():
    from scipy.spatial.transform import Rotation

    u = np.concatenate([np.random.default_rng(0).normal(size=(50, 3)),
                        [[-1.0, 0, 0], [1.0, 0, 0], [0, 0, -2.0]]])
    q = physics._quat_x_to(u)
    assert np.all(np.isfinite(q)) and np.allclose(np.linalg.norm(q, axis=1), 1.0)
    x = Rotation.from_quat(q[:, [1, 2, 3, 0]]).apply([1.0, 0, 0])
    np.testing.assert_allclose(x, u / np.linalg.norm(u, axis=1, keepdims=True), atol=1e-12)
