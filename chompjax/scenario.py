"""Scenarios: robot, ring, cylinder, task-planner and step-planner parameters, from TOML.

A scenario file (see ``chompjax/scenarios/*.toml``)::

    name = "pr2-paper"
    robot = "pr2"
    torso_height = 0.15                 # PR2 only [m]
    [ring]                              # a preset name, or explicit values
    preset = "pr2-paper"                # d_ring, thickness, youngs_modulus, ... override
    [cylinder]
    top_centre = [0.60, 0.0, 0.75]      # world [m]
    axis = [0.0, 0.0, 1.0]              # out of the top face
    direction = [1.0, 0.0, 0.0]         # assembly direction (x of the cylinder frame)
    radius = 0.05
    height = 0.25
    [start]                             # grasp-frame positions in the cylinder frame [m]
    left = [-0.09, 0.035, 0.02]
    right = [-0.09, -0.035, 0.02]
    # or: auto = true (or no [start]): derived from R, the ring and D_max
    # (chompjax.start_pose), with an optional offset = [dx, dy, dz] [m] (dy > 0: outward)
    [task]                              # Algorithm 1
    dX = 0.02
    dz = 0.007
    ...
    [planner]                           # ChompParams fields
    n = 300
    [weights]
    w_c = 1.0
    w_s = 1e-5
    w_e = 1e-3

Every field is checked; a bad one raises ``ValueError`` naming it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from chompjax import ring_energy as re
from chompjax.functional import ChompParams

SCENARIO_DIR = "scenarios"


@dataclass(frozen=True)
class TaskParams:
    """Algorithm 1 parameters (sec. 4.1), in the cylinder frame [m, rad].

    Attributes:
      dX: least advance in x of a gripper over its previous key pose.
      dX_max: largest advance in x of a gripper over its previous key pose once the ring
        is caught [m] (not in the paper; default: no limit). Short advances keep the
        grippers walking along the sides of the cylinder instead of jumping round it,
        which a fat gripper (PR2) cannot do collision-free below the top face.
      dz: descent per step; z_min: lowest key-pose height (relative to the top face).
      d_alpha: alpha increment; dD: D increment as a fraction of d_ring.
      D_init, D_max: first and largest D as fractions of d_ring (0.2, 1.2).
      D_extend: when no candidate up to D_max is feasible, the search goes on in grids of
        the same size beyond D_max, up to this D [d_ring], before Algorithm 1's fall-back
        (not in the paper; 0: off). Measured (bench_scenarios draw 0: PR2, R 45 mm, a
        ring 0.956 of the cylinder): beside the cylinder the grippers are 113-123 mm
        apart and D_max d_ring = 113 mm, so no caught step can advance dX and only the
        fall-backs' 5 mm moves remain.
      dx, dy: fall-back move (position controller tolerance).
      clearance: least sphere clearance of the arm at a key pose.
      guard_height: the planning obstacle is the cylinder extended this far above its
        top face, so grippers go round the sides, never over the top [m] (0: off; with
        PR2's fitted spheres, 0.03 m left CHOMP without collision-free paths round it).
      catch_depth: the ring counts as caught behind the cylinder once both grasp points
        are this far below the top face; until then key poses keep s_in behind the
        cylinder and s_out over its top (see chompjax.task) [m] (0: off, Algorithm 1 as
        printed; physically the strand is then dragged across the top face).
      max_steps: the assembly gives up after this many steps.
      retries: key poses a step tries, in search order, before it stops: a trajectory
        in collision (sec. 5: it is discarded) or leaving the catch moves on to the next.
      max_strain: the most the ring may be stretched, as x_d / L0 of the ring model
        (``ring_model``, eq. 1): a key pose (the fall-back included) whose x_d exceeds it
        is not a candidate, and a step whose trajectory does is discarded like one in
        collision [-] (inf, the default: no limit).
      arm_arm: the other arm's collision spheres are obstacles of each step (the arm-arm
        term: sphere-sphere distance in eq. 15 with the cost of eq. 16 / 17).
      grasp_tilt_deg: the held gripper orientation: approach axis down the cylinder axis,
        tilted about the held strand (the cylinder frame's x) by this angle towards the
        other gripper, the two grippers mirror-symmetric [deg] (0: pointing down, 90:
        reaching in horizontally from the sides; not in the paper, issue 11).
      ring_model: the ring's deformation in F_energy, the key-pose choice and the report:
        ``"held"`` (the grippers hold the ring firmly, assumption 1, so each spring keeps
        its rest length L0/2; :func:`chompjax.ring_energy.deformation_from_lengths`),
        ``"paper"`` (eq. 9 as printed) or ``"sliding"`` (eq. 9 through an eyelet on each
        grasp segment: the default with ``[holder] grasp = "sliding"``).
      catch_drape: in the catch phase a taut s_out below the top must have the drape over
        the top face as its shortest path in the ring model, not a wrap round the back
        (chompjax.task.Planner.catch_holds); false: only its chord must cross the top face.
      catch_mu: with catch_drape, a drape that is not the shortest path also holds where
        Coulomb friction of this coefficient at the top rim holds it
        (:func:`chompjax.task.drape_holds`); 0 (the default): only the shortest path holds.
      catch_back: in the catch phase, where fewer than ``retries`` candidates of
        Algorithm 1's grid (alpha 0 to pi/2: ahead of the other gripper) keep the catch
        rules, search the same grid mirrored behind it (alpha 0 to -pi/2) as well, its
        candidates after those ahead (not in the paper; chompjax.key_poses._search_grids has
        the measurement); false: Algorithm 1's grid only.
      key_pose: ``"paper"`` (Algorithm 1: the first feasible candidate in its search
        order) or ``"least_stretch"`` (of the feasible candidates, the one with the least
        deformation under ``ring_model``; ties keep Algorithm 1's order) or ``"wall"``
        (Algorithm 1's until the ring is caught, then key poses along the cylinder wall
        instead of its grid, each cross-bar the holder's radius + ``clearance`` off it,
        least stretched first: :func:`chompjax.key_poses.wall_candidates`; not in the
        paper).
      wall_lift, wall_lift_x: with ``key_pose = "wall"``, the wall key poses behind x =
        ``wall_lift_x`` R [-] are ``wall_lift`` [m] above the top face, those ahead at
        z_min: the ring's slack is taken up with the eyelets above the top face, so its
        back meets the wall higher (:func:`chompjax.key_poses.wall_heights`; 0: off).
      ending: ``"paper"`` (sec. 4.2 from the grippers' positions, with the catch),
        ``"eyelets"`` (the same on the chord through a sliding grasp's eyelets, not the
        outside grasp points) or ``"replay"`` (after each step that leaves the ring
        caught, the physics replay of the plan so far lets go of the ring, and it is
        inserted when the released ring stays on the cylinder:
        :mod:`chompjax.release_probe`; not in the paper, measured in docs/validation.md).
    """

    dX: float = 0.02
    dX_max: float = math.inf
    dz: float = 0.007
    z_min: float = -0.02
    d_alpha: float = math.pi / 12
    dD: float = 0.1
    D_init: float = 0.2
    D_max: float = 1.2
    D_extend: float = 0.0
    dx: float = 0.005
    dy: float = 0.005
    clearance: float = 0.005
    guard_height: float = 0.0
    catch_depth: float = 0.01
    max_steps: int = 12
    retries: int = 3
    max_strain: float = math.inf
    arm_arm: bool = False
    grasp_tilt_deg: float = 0.0
    ring_model: str = "held"
    catch_drape: bool = True
    catch_mu: float = 0.0
    catch_back: bool = True
    key_pose: str = "least_stretch"
    wall_lift: float = 0.0
    wall_lift_x: float = 0.25
    ending: str = "paper"


#: the allowed values of TaskParams' string fields
TASK_CHOICES = {"ring_model": re.RING_MODELS, "key_pose": ("paper", "least_stretch", "wall"),
                "ending": ("paper", "replay", "eyelets")}


@dataclass(frozen=True)
class CylinderSpec:
    """The cylinder: world pose of its top face and its size [m]."""

    top_centre: tuple
    axis: tuple
    direction: tuple
    radius: float
    height: float

    def frame(self) -> np.ndarray:
        """Rotation whose columns are the cylinder frame's x (assembly direction), y, z
        (axis) in world coordinates."""
        z = np.asarray(self.axis, float)
        z = z / np.linalg.norm(z)
        x = np.asarray(self.direction, float)
        x = x - z * (x @ z)
        if np.linalg.norm(x) < 1e-9:
            raise ValueError(f"cylinder.direction {self.direction} is parallel to the axis "
                             f"{self.axis}: give a direction across the axis")
        x = x / np.linalg.norm(x)
        return np.column_stack([x, np.cross(z, x), z])

    def to_world(self, p_cyl) -> np.ndarray:
        return np.asarray(self.top_centre) + np.asarray(p_cyl) @ self.frame().T

    def to_cyl(self, p_world) -> np.ndarray:
        return (np.asarray(p_world) - np.asarray(self.top_centre)) @ self.frame()

    @property
    def centre(self) -> np.ndarray:
        """Mid-height point on the axis (world) [m]."""
        r = self.frame()
        return np.asarray(self.top_centre) - 0.5 * self.height * r[:, 2]


@dataclass(frozen=True)
class Scenario:
    """Everything one assembly plan needs."""

    name: str
    robot: str
    ring: re.Ring
    cylinder: CylinderSpec
    start_left: tuple | None     # None: derived (chompjax.start_pose, Planner.start_points)
    start_right: tuple | None
    task: TaskParams = field(default_factory=TaskParams)
    planner: ChompParams = field(default_factory=ChompParams)
    torso_height: float | None = None
    source: str = ""
    holder: object = None      # chompjax.robots.Holder on both grippers ([holder]), or None
    start_offset: tuple = (0.0, 0.0, 0.0)   # [m], moves a derived start (left's; y mirrored)

    @property
    def grasp(self) -> str:
        """How the grippers hold the ring: the holder's ``grasp`` ("firm" or "sliding",
        ``[holder] grasp``), firm without a holder (the paper's assumption 1)."""
        return "firm" if self.holder is None else self.holder.grasp

    @property
    def eyelet(self) -> str:
        """How a sliding grasp's eyelets sit on the cross-bars (``[holder] eyelet``:
        "fixed" or "swivel"), "fixed" without a holder."""
        return "fixed" if self.holder is None else self.holder.eyelet


def _vec3(tbl: dict, key: str, where: str) -> tuple:
    if key not in tbl:
        raise ValueError(f"scenario field {where}.{key} is missing (a list of 3 numbers)")
    v = tbl[key]
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"scenario field {where}.{key} must be 3 finite numbers, got {v!r}")
    return tuple(float(x) for x in a)


def _num(tbl: dict, key: str, where: str, default=None, *, positive=False, minimum=None):
    if key not in tbl:
        if default is None:
            raise ValueError(f"scenario field {where}.{key} is missing")
        return default
    v = tbl[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"scenario field {where}.{key} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ValueError(f"scenario field {where}.{key} must be > 0, got {v!r}")
    if minimum is not None and v < minimum:
        raise ValueError(f"scenario field {where}.{key} must be >= {minimum}, got {v!r}")
    return v


def _check_keys(tbl: dict, allowed, where: str):
    extra = sorted(set(tbl) - set(allowed))
    if extra:
        raise ValueError(f"unknown scenario field(s) {[f'{where}.{k}' for k in extra]}; "
                         f"allowed: {sorted(allowed)}")


RING_FIELDS = ("preset", "name", "d_ring", "thickness", "youngs_modulus", "density",
               "elongation_at_break", "g_w")


def _ring(tbl: dict) -> re.Ring:
    _check_keys(tbl, RING_FIELDS, "ring")
    base = None
    if "preset" in tbl:
        if tbl["preset"] not in re.RINGS:
            raise ValueError(f"scenario field ring.preset = {tbl['preset']!r} is not a preset; "
                             f"use one of {sorted(re.RINGS)}")
        base = re.RINGS[tbl["preset"]]
    vals = {}
    for k in RING_FIELDS[2:]:
        if k in tbl:
            vals[k] = _num(tbl, k, "ring", minimum=0.0 if k == "g_w" else None,
                           positive=k != "g_w")
        elif base is not None:
            vals[k] = float(getattr(base, k))
        else:
            raise ValueError(f"scenario field ring.{k} is missing (or give ring.preset)")
    name = tbl.get("name", base.name if base is not None else "ring")
    try:
        return re.Ring(name=str(name), **vals)
    except ValueError as err:
        raise ValueError(f"scenario field ring: {err}") from err


def scenario_from_dict(d: dict, source: str = "") -> Scenario:
    """Build and validate a :class:`Scenario` from parsed TOML."""
    _check_keys(d, ("name", "robot", "torso_height", "ring", "cylinder", "start", "task",
                    "planner", "weights", "description", "holder"), "")
    if "robot" not in d or not isinstance(d["robot"], str):
        raise ValueError("scenario field robot is missing (e.g. robot = \"pr2\")")
    for sec in ("ring", "cylinder"):
        if not isinstance(d.get(sec), dict):
            raise ValueError(f"scenario section [{sec}] is missing")
    ring, cyl = _ring(d["ring"]), _cylinder(d["cylinder"])
    start_left, start_right, start_offset = _start(d.get("start", {"auto": True}))
    task = _task(d.get("task", {}))
    planner = _planner(d.get("planner", {}), d.get("weights", {}))
    torso = d.get("torso_height")
    if torso is not None:
        torso = _num(d, "torso_height", "", positive=False, minimum=0.0)
    holder = _holder(d["holder"], ring) if "holder" in d else None
    if holder is not None:
        ring = dataclasses.replace(ring, eyelet_at=holder.eyelet_at)
    return Scenario(
        name=str(d.get("name", "scenario")), robot=d["robot"], ring=ring, cylinder=cyl,
        start_left=start_left, start_right=start_right,
        task=_task_for_grasp(task, holder, d.get("task", {})), planner=planner,
        torso_height=torso, source=source, holder=holder, start_offset=start_offset)


def _task_for_grasp(task: TaskParams, holder, tbl: dict) -> TaskParams:
    """A sliding grasp ([holder] grasp = "sliding") takes the "sliding" ring model by
    default (eq. 9, the springs in series, through the eyelets: the tension equalises round
    the ring). The firm grasp's "held" model and the ending by replay (its probes hold the
    ring's vertices) are refused with it."""
    if holder is None or holder.grasp != "sliding":
        if task.ending == "eyelets":
            raise ValueError("scenario field task.ending = 'eyelets' tests sec. 4.2's chord "
                             "through a sliding grasp's eyelets: it needs [holder] grasp = "
                             "'sliding'; use ending = 'paper' or 'replay'")
        return task
    if tbl.get("ring_model") == "held":
        raise ValueError("scenario field task.ring_model = 'held' assumes the firm grasp (each "
                         "strand keeps its own rest length); with [holder] grasp = 'sliding' "
                         "the ring slides through the eyelets: use ring_model = 'sliding' "
                         "(eq. 9 through them) or 'paper' (eq. 9 as printed)")
    if task.ending == "replay":
        raise ValueError(f"scenario field task.ending = {task.ending!r} is not available with "
                         "[holder] grasp = 'sliding' (the replay probes hold the ring's "
                         "vertices): use ending = 'paper' or 'eyelets'")
    return task if "ring_model" in tbl else dataclasses.replace(task, ring_model="sliding")


def _cylinder(c: dict) -> CylinderSpec:
    """[cylinder]: top centre, axis and assembly direction (world) [m], radius, height [m]."""
    _check_keys(c, ("top_centre", "axis", "direction", "radius", "height"), "cylinder")
    cyl = CylinderSpec(
        top_centre=_vec3(c, "top_centre", "cylinder"),
        axis=_vec3(c, "axis", "cylinder"),
        direction=_vec3(c, "direction", "cylinder") if "direction" in c else (1.0, 0.0, 0.0),
        radius=_num(c, "radius", "cylinder", positive=True),
        height=_num(c, "height", "cylinder", positive=True),
    )
    if np.linalg.norm(cyl.axis) < 1e-9:
        raise ValueError(f"scenario field cylinder.axis must be non-zero, got {cyl.axis}")
    cyl.frame()
    return cyl


def _task_value(tbl: dict, name: str):
    """One [task] field, checked by its kind (integer, switch, choice, angle, number)."""
    v = tbl[name]
    if name == "max_steps":
        if not isinstance(v, int) or v < 1:
            raise ValueError(f"scenario field task.max_steps must be an integer >= 1, got {v!r}")
        return v
    if name in ("arm_arm", "catch_drape", "catch_back"):
        if not isinstance(v, bool):
            raise ValueError(f"scenario field task.{name} must be true or false, got {v!r}")
        return v
    if name in TASK_CHOICES:
        if v not in TASK_CHOICES[name]:
            raise ValueError(f"scenario field task.{name} = {v!r} is not one of "
                             f"{list(TASK_CHOICES[name])}")
        return v
    if name == "grasp_tilt_deg":
        v = _num(tbl, name, "task")
        if not -90.0 <= v <= 90.0:
            raise ValueError(f"scenario field task.grasp_tilt_deg must lie in [-90, 90] "
                             f"degrees (0: grippers pointing down the cylinder axis, "
                             f"90: reaching in from the sides), got {v!r}")
        return float(v)
    if name == "retries":
        if _num(tbl, name, "task", positive=True) != int(v) or v < 1:
            raise ValueError(f"scenario field task.retries must be a whole number >= 1 (key "
                             f"poses tried per step), got {v!r}")
        return int(v)
    if name == "wall_lift_x":
        v = _num(tbl, name, "task")
        if not -1.0 <= v <= 1.0:
            raise ValueError(f"scenario field task.wall_lift_x must lie in [-1, 1] (a "
                             f"fraction of the cylinder radius along x), got {v!r}")
        return float(v)
    zero_ok = name in ("guard_height", "catch_depth", "catch_mu", "wall_lift")
    return _num(tbl, name, "task", positive=not zero_ok and name != "z_min",
                minimum=0.0 if zero_ok else None)


def _task(tbl: dict) -> TaskParams:
    """[task]: Algorithm 1's and the planner's task settings, each checked, then checked
    against each other."""
    _check_keys(tbl, [f.name for f in dataclasses.fields(TaskParams)], "task")
    task = TaskParams(**{f.name: _task_value(tbl, f.name)
                         for f in dataclasses.fields(TaskParams) if f.name in tbl})
    if task.catch_depth > 0 and task.catch_depth > -task.z_min + 1e-12:
        raise ValueError(f"scenario field task.catch_depth ({task.catch_depth}) must not exceed "
                         f"-task.z_min ({-task.z_min}): the key poses stop descending at "
                         "z_min, so the ring would never count as caught")
    if task.dX_max < task.dX:
        raise ValueError(f"scenario field task.dX_max ({task.dX_max}) must be >= task.dX "
                         f"({task.dX})")
    if task.D_max <= task.D_init:
        raise ValueError(f"scenario field task.D_max ({task.D_max}) must exceed task.D_init "
                         f"({task.D_init})")
    if task.D_extend != 0.0 and task.D_extend <= task.D_max:
        raise ValueError(f"scenario field task.D_extend ({task.D_extend}) must be 0 (off) or "
                         f"exceed task.D_max ({task.D_max})")
    return task


def _planner(pl: dict, w: dict) -> ChompParams:
    """[planner] and [weights]: the step planner's settings and eq. 4's weights."""
    pl = dict(pl)
    _check_keys(w, ("w_c", "w_s", "w_e"), "weights")
    fields_ = {f.name for f in dataclasses.fields(ChompParams)}
    _check_keys(pl, fields_ - {"w_c", "w_s", "w_e"}, "planner")
    for k in w:
        pl[k] = _num(w, k, "weights", minimum=0.0)
    try:
        return ChompParams(**pl)
    except (TypeError, ValueError) as err:
        raise ValueError(f"scenario section [planner]/[weights]: {err}") from err


def _start(s) -> tuple:
    """[start]: ``left`` and ``right`` grasp points [m] (cylinder frame), or ``auto = true``
    with an optional ``offset`` [m] (chompjax.start_pose): (left, right, offset)."""
    if not isinstance(s, dict):
        raise ValueError("scenario section [start] must be a table (left, right or auto)")
    _check_keys(s, ("left", "right", "auto", "offset"), "start")
    auto = s.get("auto", False)
    if not isinstance(auto, bool):
        raise ValueError(f"scenario field start.auto must be true or false, got {auto!r}")
    if not auto:
        if "offset" in s:
            raise ValueError("scenario field start.offset needs start.auto = true")
        return _vec3(s, "left", "start"), _vec3(s, "right", "start"), (0.0, 0.0, 0.0)
    given = sorted(k for k in ("left", "right") if k in s)
    if given:
        raise ValueError(f"scenario field(s) {['start.' + k for k in given]} conflict with "
                         "start.auto = true: give the points or auto, not both")
    off = _vec3(s, "offset", "start") if "offset" in s else (0.0, 0.0, 0.0)
    return None, None, off


def _holder(tbl, ring: re.Ring):
    """[holder]: length, radius [m], width [m] (default: the ring's grasp width g_w),
    grasp (``"firm"``, the default, or ``"sliding"``), eyelet_at [-] (where a sliding
    grasp's eyelet is on the cross-bar) and eyelet (``"fixed"``, the default, or
    ``"swivel"``): :class:`chompjax.robots.Holder`."""
    from chompjax.robots import Holder

    if not isinstance(tbl, dict):
        raise ValueError("scenario section [holder] must be a table (length, radius, width)")
    _check_keys(tbl, ("length", "radius", "width", "grasp", "eyelet_at", "eyelet"), "holder")
    kw = {"length": _num(tbl, "length", "holder", positive=True)}
    kw["radius"] = _num(tbl, "radius", "holder", default=0.004, positive=True)
    kw["width"] = _num(tbl, "width", "holder", default=float(ring.g_w), positive=True)
    kw["grasp"] = tbl.get("grasp", "firm")
    kw["eyelet"] = tbl.get("eyelet", "fixed")
    if "eyelet_at" in tbl:
        kw["eyelet_at"] = _num(tbl, "eyelet_at", "holder", minimum=0.0)
    try:
        return Holder(**kw)
    except ValueError as err:
        raise ValueError(f"scenario field {err}") from err


def builtin_scenarios() -> dict:
    """Built-in scenario name -> TOML path."""
    out = {}
    for entry in resources.files("chompjax").joinpath(SCENARIO_DIR).iterdir():
        if entry.name.endswith(".toml"):
            out[entry.name[:-5]] = str(entry)
    return dict(sorted(out.items()))


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML file by path."""
    builtins = builtin_scenarios()
    if name_or_path in builtins:
        path = builtins[name_or_path]
    elif os.path.isfile(name_or_path):
        path = name_or_path
    elif name_or_path.endswith(".toml") or os.path.sep in name_or_path:
        raise FileNotFoundError(f"scenario file not found: {name_or_path!r}")
    else:
        raise ValueError(f"unknown scenario {name_or_path!r}: use one of {sorted(builtins)} "
                         f"or a path to a .toml file")
    with open(path, "rb") as f:
        try:
            d = tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"scenario file {path!r} is not valid TOML: {err}") from err
    return scenario_from_dict(d, source=path)


def scenario_text(sc: Scenario) -> str:
    """The scenario's TOML source text (copied into plan folders)."""
    if sc.source and os.path.isfile(sc.source):
        with open(sc.source, encoding="utf-8") as f:
            return f.read()
    return ""


def with_planner(sc: Scenario, **changes) -> Scenario:
    """A copy of the scenario with planner fields changed (e.g. n, max_iters)."""
    return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **changes))
