"""One target-driven grasping trial: the state machine of seed 001 §3.4 (Algorithms 1–4).

Each iteration: *recognition* (render the camera; the ``gt`` detector sees object k where at
least ``min_pixels`` of it are visible, with confidence 1), then *grasping* (the ``gt``
grasper: antipodal candidates inside the chosen object's visible mask, each tested on a copy
of the object alone, :mod:`clutterkit.synth.grasp_labels`; the tested ones are the grasp set), then
*analysis* (what reached which tray). States as Table 3.2: TargetGrasp when the target is
seen; NonTargetGrasp otherwise, aimed at the seen non-target that hides most of the
target's silhouette (the largest seen one when none does), placed in the non-target tray.

Active segmentation (§3.3): the closed gripper goes round the object's bounding box padded
by 17 px (at 640 px width; scaled to the camera), from its bottom-right corner, just above
the table; each side is swept with the palm's long axis along it (the gripper lifted and
turned at the corners), so only the palm's narrow side meets what is in the way. It runs when no grasp is found for the aimed object, when the next grasp of a
failed one collides with another object (Algorithm 4), and, for the target, when less than
``push_visibility`` of it is visible (at most ``visibility_pushes`` times per trial).

Recognition with a trained detector (``detector`` = a training run folder,
:mod:`clutterkit.sim.detector`), Algorithm 2: the model runs on the camera frame; detections
scoring below the current threshold (``threshold``, 0.8 as the thesis's §4.7 detection
tests; Algorithm 1 writes 0.85) or whose mask centroid lies outside the detection area are
dropped. TargetGrasp on the best detection of the target's category; else NonTargetGrasp on
the best-scoring other detection; else NothingFound: a free grasp anywhere in the workspace
carries one object to the recognition area (the table's centre, under the camera), and the
state becomes MovedToRecogArea. Nothing found again in that state lowers the threshold by
``threshold_step`` (0.1); below ``min_threshold`` (0.45) the trial fails with "Detection
Confidence Too Low (< 0.45)". The *predicted* mask is the grasp region (the ``gt`` grasper
samples its points there and tests the object most of the mask covers; GR-ConvNet keeps its
peaks there) and its padded box is the push. The low-visibility push compares the predicted
target mask with the target class's full size on the detector's training frames
(:meth:`clutterkit.sim.detector.RunDetector.visible_share`): a mask under ``push_visibility``
of it is an object mostly hidden, so the loop pushes round it as the oracle does round a
target under ``push_visibility`` visible (active segmentation without the oracle).

Perception against grasping: every TargetGrasp records the mask IoU of the acted-on target
detection with the target's true visible mask; a trial's ``perception`` is ``matched``
(every one ≥ ``match_iou``, 0.5), ``wrong`` (one below: another object taken for the
target) or ``missed`` (the target was never detected). A failed trial is a perception
failure unless ``matched``, else a grasping failure (:mod:`clutterkit.sim.report`).

Failures, exactly Table 4.2 (:data:`FAILURES`). With the ``gt`` detector the confidence
never drops, so "Detection Confidence Too Low" cannot occur, and seeing nothing at all means
nothing is left in the area ("Target Out of Detection Area"). A trial that runs
``max_iterations`` iterations without ending (grasps that hold but drop on the way, over
and over) ends as "Failed To Find Grasp Point (> 3)".
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from clutterkit.grasp.rects import GraspCandidate, rect_grasp
from clutterkit.sim import detector
from clutterkit.synth.grasp_labels import (
    APPROACH,
    LabelConfig,
    execute_grasp,
    grasp_candidates,
    label_grasps,
    pixel_points,
)
from clutterkit.synth.grasp_world import GraspWorld, WorldConfig
from clutterkit.synth.gripper import Gripper, GripperConfig
from clutterkit.train.grconv import GRConvGrasper

FAILURES = (
    "Target in NonTargetTray",
    "NonTarget in TargetTray",
    "Failed To Find Grasp Point (> 3)",
    "Detection Confidence Too Low (< 0.45)",
    "Too Many Isolation Steps (> 10)",
    "Target Out of Detection Area",
)
"""The failure reasons of Table 4.2, verbatim."""

_GRASPERS: dict = {}  # this worker's loaded GR-ConvNet, by run folder
HOME = (0.0, 0.0, 0.68)  # tool point parked above the rays' start (0.6 m) and out of the way


@dataclass
class TrialConfig:
    """Everything one trial needs besides the scenario and the seed."""

    world: WorldConfig = field(default_factory=WorldConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    min_pixels: int = field(default=30, metadata={"min": 1})
    """The gt detector sees an object with at least this many visible pixels."""
    push_visibility: float = field(default=0.15, metadata={"min": 0.0, "max": 1.0})
    """Push around the target when less than this fraction of it is visible."""
    visibility_pushes: int = field(default=2, metadata={"min": 0})
    """Most pushes per trial for low visibility alone."""
    pad_px: float = field(default=17.0, metadata={"min": 0.0})
    """Box padding of a segmentation step at 640 px image width (§3.3)."""
    push_speed: float = field(default=0.2, metadata={"min": 0.01})
    """Speed of the sweep along each side of a segmentation step, m/s (the thesis states
    none; 0.1 before issue 30, which doubled the steps of every push for the same sweep)."""
    max_segmentation_steps: int = field(default=10, metadata={"min": 0})
    """More segmentation steps than this fail the trial (Algorithm 1)."""
    max_find_failures: int = field(default=3, metadata={"min": 0})
    """More consecutive 'no grasp found' than this fail the trial (Algorithm 3)."""
    max_iterations: int = field(default=30, metadata={"min": 1})
    """Safety cap on iterations (module doc)."""
    carry_height: float = field(default=0.3, metadata={"min": 0.05})
    """Most tool height while carrying to a tray, metres: the carry goes as high as the held
    object's bottom needs to clear every other object and the tray walls by ``clearance``."""
    lift_off: float = field(default=0.05, metadata={"min": 0.005})
    """First lift after closing, metres: then the loop sees what the fingers hold."""
    clearance: float = field(default=0.03, metadata={"min": 0.005})
    """Fingertips this far above the highest object on free-air moves (going round a push's
    box, coming to a grasp), metres."""
    grasper: str = "gt"
    """``gt`` (the best simulated label) or a GR-ConvNet run folder (``clutterkit train grconvnet``)."""
    detector: str = "gt"
    """``gt`` (what the renderer sees) or a training run folder (``clutterkit train``)."""
    threshold: float = field(default=0.8, metadata={"min": 0.0, "max": 1.0})
    """Starting detection confidence threshold (Algorithm 2)."""
    threshold_step: float = field(default=0.1, metadata={"min": 0.0, "max": 1.0})
    """Threshold decrease when nothing is found after a move to the recognition area."""
    min_threshold: float = field(default=0.45, metadata={"min": 0.0, "max": 1.0})
    """A threshold below this fails the trial (Table 4.2)."""
    match_iou: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """A target detection is right when its mask IoU with the true visible mask reaches this."""


@dataclass
class TrialResult:
    """What a trial did: ``success`` (target in the target tray), ``failure`` (a
    :data:`FAILURES` entry or None), ``visibility`` (visible / full-silhouette pixels of the
    target after the scene was built), ``segmentation_moves``, ``grasp_attempts``,
    ``states`` (per iteration), ``sim_steps``, wall ``seconds``, the detection
    ``threshold`` at the end, ``target_ious`` (mask IoU of each acted-on target detection
    with the true visible mask) and ``perception`` (``matched``, ``wrong`` or ``missed``,
    module doc)."""

    scenario: str
    index: int
    target: str
    objects: list[str]
    success: bool
    failure: str | None
    visibility: float
    segmentation_moves: int
    grasp_attempts: int
    states: list[str]
    sim_steps: int
    seconds: float
    threshold: float
    target_ious: list[float]
    perception: str

    def to_dict(self) -> dict:
        """Plain JSON-ready dict."""
        return asdict(self)


@dataclass
class Aim:
    """What recognition chose: ``state`` (TargetGrasp, NonTargetGrasp or NothingFound),
    ``mask`` (H, W) bool, the grasp region (and the push's box), and ``obj``, the object
    most of the region covers (None: none)."""

    state: str
    mask: np.ndarray
    obj: int | None


@dataclass
class Seen:
    """The gt detector's view: per object k, visible pixel count, visible and full masks;
    the camera's colour (H, W, 3 uint8) and depth (H, W float32 m) images."""

    pixels: np.ndarray
    visible: list[np.ndarray]
    amodal: list[np.ndarray]
    depth: np.ndarray
    color: np.ndarray
    fractions: list[float]
    """Visible fraction of each object's own silhouette
    (:meth:`~clutterkit.synth.render.RenderResult.visible_fractions`)."""


def detect(world: GraspWorld, config: TrialConfig) -> Seen:
    """Render and list what the camera sees (objects outside the area count as unseen)."""
    result = world.render()
    n = len(world.names)
    visible = [result.instance_ids == k + 1 for k in range(n)]
    pixels = np.array([int(m.sum()) if world.in_area(k) else 0 for k, m in enumerate(visible)])
    pixels[pixels < config.min_pixels] = 0
    return Seen(pixels, visible, result.amodal, result.depth, result.color,
                result.visible_fractions())


def visibility(seen: Seen, k: int) -> float:
    """Visible fraction of object ``k``'s own silhouette (0 when unseen: outside the area or
    under ``min_pixels``)."""
    return seen.fractions[k] if seen.pixels[k] else 0.0


def mask_points(world: GraspWorld, seen: Seen, mask: np.ndarray, count: int,
                rng: np.random.Generator) -> np.ndarray:
    """World x, y (P, 2) of up to ``count`` pixels of ``mask`` (H, W bool; drawn from
    ``rng``), back-projected with the depth image through ``world``'s camera
    (:func:`clutterkit.synth.grasp_labels.pixel_points`)."""
    return pixel_points(mask, seen.depth, world.K, world.cam_to_world, count, rng)


def load_grasper(run: str):
    """This worker's GR-ConvNet grasper of run folder ``run`` (loaded once). Load it before
    the first render: importing torch after the EGL context exists crashes the process."""
    if _GRASPERS.get("run") != run:
        _GRASPERS.update(run=run, model=GRConvGrasper(run))
    return _GRASPERS["model"]


class Trial:
    """The state machine of one trial in ``world`` (built already; target = object 0)."""

    def __init__(self, world: GraspWorld, config: TrialConfig, rng: np.random.Generator):
        self.world, self.config, self.rng = world, config, rng
        physics = world.physics
        self.gripper = Gripper(world.client, physics.step, physics.options.time_step,
                               config.gripper, home=HOME)
        self.seg_steps = 0
        self.attempts = 0
        self.states: list[str] = []
        self.threshold = config.threshold
        self.target_ious: list[float] = []
        self._workspace: np.ndarray | None = None

    # ------------------------------------------------------------------ recognition
    def workspace(self) -> np.ndarray:
        """(H, W) bool: the pixels whose ray meets the table inside the detection area."""
        if self._workspace is None:
            cam = self.world.config.camera
            v, u = np.mgrid[0:cam.height, 0:cam.width]
            xy = self.world.pixel_to_world(u.ravel(), v.ravel())[:, :2]
            hx, hy = self.world.config.area_half
            inside = (np.abs(xy[:, 0]) <= hx) & (np.abs(xy[:, 1]) <= hy)
            self._workspace = inside.reshape(cam.height, cam.width)
        return self._workspace

    def _under(self, mask: np.ndarray, seen: Seen) -> int | None:
        """The object most of ``mask`` (H, W bool) covers in the rendered view (None: none)."""
        counts = [int((mask & v).sum()) for v in seen.visible]
        return int(np.argmax(counts)) if counts and max(counts) > 0 else None

    def recognise(self, seen: Seen) -> Aim | None:
        """Algorithm 2 (module doc): the aim of this iteration; None when the ``gt``
        detector sees nothing at all."""
        cfg = self.config
        if cfg.detector == "gt":
            k = self._aim(seen)
            if k is None:
                return None
            return Aim("TargetGrasp" if k == 0 else "NonTargetGrasp", seen.visible[k], k)
        area = self.workspace()
        kept = []
        for d in detector.load_detector(cfg.detector)(seen.color, seen.depth):
            v, u = np.nonzero(d.mask)
            if d.score >= self.threshold and len(u) and area[int(v.mean()), int(u.mean())]:
                kept.append(d)
        target = [d for d in kept if d.name == self.world.names[0]]
        if target or kept:
            best = (target or kept)[0]
            state = "TargetGrasp" if target else "NonTargetGrasp"
            return Aim(state, best.mask, self._under(best.mask, seen))
        # NothingFound: a free grasp on the whole workspace; the gt grasper takes the most
        # visible object there, GR-ConvNet its best peak anywhere in the area
        obj = int(np.argmax(seen.pixels)) if seen.pixels.max(initial=0) > 0 else None
        mask = seen.visible[obj] if cfg.grasper == "gt" and obj is not None else area
        return Aim("NothingFound", mask, obj)

    def target_share(self, aim: Aim, seen: Seen) -> float | None:
        """How much of the target the aimed region shows: the oracle's visible fraction of its
        silhouette, or, for a learned detector, the predicted mask's pixels over the target
        class's full size on the training frames (:meth:`RunDetector.visible_share`; None:
        unknown, no push)."""
        if self.config.detector == "gt":
            return visibility(seen, 0)
        return detector.load_detector(self.config.detector).visible_share(self.world.names[0],
                                                                          aim.mask)

    def _target_iou(self, aim: Aim, seen: Seen) -> float:
        """Mask IoU of the aimed region with the target's true visible mask."""
        from clutterkit.evaluate.quality import mask_iou_matrix  # start-up: defers pycocotools
        from clutterkit.masks import encode_rle  # start-up: defers pycocotools

        return float(mask_iou_matrix([encode_rle(aim.mask)], [encode_rle(seen.visible[0])])[0, 0])

    # ------------------------------------------------------------------ modules
    def grasps_for(self, aim: Aim, seen: Seen,
                   wanted: int | None = None) -> tuple[list[GraspCandidate], bool]:
        """Grasps in ``aim``'s region (best first) and whether any candidate collided with
        another object: the gt grasper's tested labels on the object the region covers
        (testing stops after ``wanted`` labels: the loop tries the ``wanted``-th), or
        GR-ConvNet's peaks in the region."""
        w, cfg = self.world, self.config
        if cfg.grasper != "gt":
            return self._network_grasps(aim.mask, seen), False
        k = aim.obj
        if k is None:
            return [], False
        pts = mask_points(w, seen, aim.mask, cfg.labels.samples, self.rng)
        handle = w.handles[k]
        candidates = grasp_candidates(w.client, handle, pts, w.com(k), cfg.gripper,
                                      cfg.labels, ignore=(self.gripper.body,))
        body = w.body(w.names[k])
        labels = label_grasps(body, w.physics.pose(handle), candidates, w.physics.shapes,
                              cfg.gripper, cfg.labels, limit=wanted)
        return labels, any(c.collides for c in candidates)

    def _network_grasps(self, mask: np.ndarray, seen: Seen) -> list[GraspCandidate]:
        w, cfg = self.world, self.config
        found = load_grasper(cfg.grasper).rects(seen.color, seen.depth, mask, w.K[0, 0])
        return [rect_grasp(rect, seen.depth, w.K, w.cam_to_world, cfg.labels.grasp_depth,
                           cfg.gripper.tip_offset + 0.002) for rect, _q in found]

    def segmentation_step(self, mask: np.ndarray) -> None:
        """§3.3: the closed gripper round the padded box of ``mask`` (H, W bool)."""
        w, g = self.world, self.gripper
        v, u = np.nonzero(mask)
        pad = self.config.pad_px * w.config.camera.width / 640.0
        u0, u1, v0, v1 = u.min() - pad, u.max() + pad, v.min() - pad, v.max() + pad
        z = self.config.gripper.tip_offset + 0.008
        corners = w.pixel_to_world(np.array([u1, u0, u0, u1, u1]), np.array([v1, v1, v0, v0, v1]),
                                   z=z)
        g.close(steps=30)
        clear = self.clear_height()
        for k, (a, b) in enumerate(zip(corners[:-1], corners[1:], strict=True)):
            # the palm's long axis along the side, turned above everything: the sweep is
            # the palm's narrow side, never its length
            yaw = float(np.arctan2(-(b - a)[0], (b - a)[1]))
            if k == 0:  # free air above everything: no need to fly there
                g.teleport(np.array([a[0], a[1], clear]), yaw)
            g.move([a[0], a[1], clear], yaw=yaw)
            g.descend(a, yaw, self.config.clearance)
            g.move(b, speed=self.config.push_speed)
            g.move([b[0], b[1], clear])
        g.teleport(HOME)
        w.settle(400)
        self.seg_steps += 1

    def clear_height(self) -> float:
        """Tool height (m) whose fingertips clear the top of every object by
        ``clearance``: the gripper travels through free air there, and is put there at once
        from its parking spot (nothing lies between, so flying there would only cost steps)."""
        return self.world.physics.top() + self.config.clearance + self.config.gripper.tip_offset

    def pick_and_place(self, grasp: GraspCandidate, destination: tuple[float, float]) -> bool:
        """Execute ``grasp``, lift, carry to ``destination`` (world x, y, metres: a tray's or
        the recognition area's centre) and let go; True when the fingers held an object at
        carrying height (whichever it was: the analysis checks where each object went). The
        carry height and the release height follow what is held (``carry_height``)."""
        w, g, cfg = self.world, self.gripper, self.config
        self.attempts += 1
        start = grasp.centre + [0.0, 0.0, APPROACH]  # where execute_grasp comes down from
        g.teleport([start[0], start[1], max(self.clear_height(), start[2])], grasp.yaw)
        execute_grasp(g, grasp, clearance=cfg.clearance)
        g.move(g.position + [0.0, 0.0, cfg.lift_off], speed=0.2)
        held = g.held(w.handles)
        if held:
            # the held object's bottom hangs this far below the tool point
            hang = g.position[2] - min(w.physics.z_range(h)[0] for h in held)
            others = [h for h in w.handles if h not in held]
            top = max([w.config.tray_wall, *(w.physics.z_range(h)[1] for h in others)])
            carry = min(max(g.position[2], top + cfg.clearance + hang), cfg.carry_height)
            g.move([g.position[0], g.position[1], carry], speed=0.2)
            held = g.held(w.handles)
        if held:
            over = np.array([destination[0], destination[1], g.position[2]])
            g.move(over, speed=0.25)
            # let go with the object's bottom a clearance above the tray's walls
            release = max(w.config.tray_wall + cfg.clearance + hang, over[2] - 0.12)
            g.move([over[0], over[1], min(release, over[2])], speed=0.2)
        g.open(steps=60)
        g.move(g.position + [0.0, 0.0, 0.1])
        g.teleport(HOME)
        w.settle(400)
        return held

    # ------------------------------------------------------------------ the loop
    def _aim(self, seen: Seen) -> int | None:
        """The gt detector's object to grasp: the target when seen, else the seen non-target
        hiding most of the target's silhouette, else the largest seen non-target; None:
        nothing."""
        if seen.pixels[0] > 0:
            return 0
        target_full = seen.amodal[0]
        cover = [int((seen.visible[k] & target_full).sum()) if seen.pixels[k] else -1
                 for k in range(len(seen.pixels))]
        cover[0] = -1
        if max(cover) > 0:
            return int(np.argmax(cover))
        if seen.pixels[1:].max(initial=0) > 0:
            return int(np.argmax(seen.pixels[1:]) + 1)
        return None

    def _destination(self, state: str) -> tuple[float, float]:
        tray_x = self.world.config.tray_x
        return {"TargetGrasp": (tray_x, 0.0), "NonTargetGrasp": (-tray_x, 0.0),
                "NothingFound": (0.0, 0.0)}[state]

    def perception(self) -> str:
        """``matched``, ``wrong`` or ``missed`` (module doc)."""
        if not self.target_ious:
            return "missed"
        return "matched" if min(self.target_ious) >= self.config.match_iou else "wrong"

    def run(self) -> tuple[bool, str | None, float]:
        """Run to success or a failure; (success, failure reason or None, visibility of the
        target in the first view)."""
        w, cfg = self.world, self.config
        gidx, find_failures, low_vis_pushes = 0, 0, 0
        moved_to_recognition = False
        first_visibility = None
        for _ in range(cfg.max_iterations):
            if not w.in_area(0) and w.in_tray(0) == 0:
                return False, FAILURES[5], first_visibility or 0.0
            if self.seg_steps > cfg.max_segmentation_steps:
                return False, FAILURES[4], first_visibility or 0.0
            seen = detect(w, cfg)
            if first_visibility is None:
                first_visibility = visibility(seen, 0)
            aim = self.recognise(seen)
            if aim is None:  # gt: nothing left to see, and the target is not seen
                return False, FAILURES[5], first_visibility
            if aim.state == "NothingFound" and moved_to_recognition:
                # Algorithm 2: still nothing after a move to the recognition area
                self.states.append("MovedToRecogArea")
                self.threshold = round(self.threshold - cfg.threshold_step, 6)
                if self.threshold < cfg.min_threshold:
                    return False, FAILURES[3], first_visibility
                continue
            moved_to_recognition = False
            self.states.append(aim.state)
            if aim.state == "TargetGrasp":
                self.target_ious.append(round(self._target_iou(aim, seen), 4))
            share = self.target_share(aim, seen) if aim.state == "TargetGrasp" else None
            if (share is not None and share < cfg.push_visibility
                    and low_vis_pushes < cfg.visibility_pushes):
                low_vis_pushes += 1
                self.segmentation_step(aim.mask)
                continue
            grasps, collided = self.grasps_for(aim, seen, wanted=gidx + 1)
            if not grasps or gidx >= len(grasps):
                find_failures += 1
                gidx = 0
                if find_failures > cfg.max_find_failures:
                    return False, FAILURES[2], first_visibility
                if aim.state != "NothingFound":  # Algorithm 3: only an aimed grasp pushes
                    self.segmentation_step(aim.mask)
                continue
            find_failures = 0
            held = self.pick_and_place(grasps[gidx], self._destination(aim.state))
            if aim.state == "NothingFound":
                moved_to_recognition = True
            if held:
                gidx = 0
            elif collided and aim.state != "NothingFound":
                # Algorithm 4: the next grasp collides: isolate the object
                self.segmentation_step(aim.mask)
                gidx = 0
            else:
                gidx += 1
            outcome = self._analyse()
            if outcome is not None:
                return outcome[0], outcome[1], first_visibility
        return False, FAILURES[2], first_visibility or 0.0

    def _analyse(self) -> tuple[bool, str | None] | None:
        """Algorithm 4's destination checks: (success, reason) when the trial ends."""
        w = self.world
        trays = [w.in_tray(j) for j in range(len(w.names))]
        if trays[0] < 0:
            return False, FAILURES[0]
        if any(t > 0 for t in trays[1:]):
            return False, FAILURES[1]
        if trays[0] > 0:
            return True, None
        return None


def run_trial(world: GraspWorld, scenario: str, index: int, target: str,
              config: TrialConfig, rng: np.random.Generator) -> TrialResult:
    """Build ``scenario`` around ``target`` in the empty ``world`` and run one trial.
    Draws from ``rng``: the scene, then the grasp sample points."""
    start = time.perf_counter()
    world.build(scenario, target, rng)
    trial = Trial(world, config, rng)
    success, failure, vis = trial.run()
    return TrialResult(scenario, index, target, list(world.names), success, failure,
                       round(vis, 4), trial.seg_steps, trial.attempts, trial.states,
                       world.physics.steps, round(time.perf_counter() - start, 3),
                       trial.threshold, trial.target_ious, trial.perception())
