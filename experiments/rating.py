"""Rating sessions (the paper's validation study, §5.2): reference left, noisy mesh right, a 0-5 score.

Design (``protocols/validation.toml``): the stimulus list (meshes and how their noise was made) is
data the protocol points to; each session shows ``n_dummy_trials`` dummy trials (drawn from the
session's trials, marked ``dummy = 1``) and then every stimulus under the session's light(s), in a
random order in which two stimuli derived from the same reference never follow each other, the
dummy/measured boundary included (:func:`experiments.design.rating_schedule`).  The light is fixed
to the camera (``front`` or ``top-left``, :mod:`jnd.lighting`), the viewpoint is synchronised (both
meshes drawn with one camera), the initial view is the JND model's default camera
(:meth:`jnd.display.Camera.framing` of the reference).

The 10-second rule (:class:`RatingGate`): a rating key is accepted only ``min_interaction_s`` after
the pair appeared, by the session's clock; earlier rating keys are refused and counted
(``n_early_keys``).  The clock is injectable (``run_session(..., clock=...)``) so that tests need
not wait; a simulated rater lives on a virtual clock: it presses its rating at
``response_time_s`` after the onset and, if refused, again every second until accepted.  Pauses
restart the trial (its pair, its clock and its early-key count).

Interaction.  As in the paper, observers rotate freely with the mouse: dragging (any button held)
orbits the camera about the bounding-box centre, ``view.mouse_deg_per_px`` degrees per pixel (yaw
about the vertical axis, pitch up to ``view.max_pitch_deg``); the arrow keys do the same at
``view.rotation_speed_deg_s`` while held.  The time spent rotating is logged (``rotation_s``).

Simulated rater (:class:`experiments.observers.SimulatedRater`): the JND score ``S`` of the noise
(Eq. 19, :func:`jnd.score.jnd_score`) of the stimulus against its reference under the protocol's
display and the initial camera, with the trial's light (or light-independent), unless the
stimulus list gives ``jnd_score``; the rating follows the documented rule.  Each trial's pair is
also rendered offscreen at ``simulation.viewport_px``.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from datetime import timedelta
from typing import Callable

import numpy as np

import checks
from jnd.display import Camera
from jnd.errors import JndlabError
from jnd.mesh import load_mesh

from .design import STREAM_ORDER, STREAM_RATER, rating_schedule, rng_for, trial_rng
from .lifecycle import base_sidecar, check_same_display, new_sidecar, read_logged, run_trials
from .logs import RATING_COLUMNS, LogError, iso_utc, utc_now
from .observers import HumanObserver, SimulatedRater
from .protocol import file_sha256, transfer_of
from .screens import WindowSession, offscreen_renderer


class RatingGate:
    """The 10-second rule: a rating is accepted only ``min_interaction_s`` after ``onset_s``.

    Parameters
    ----------
    min_interaction_s : float, seconds
    onset_s : float, seconds
        When the pair appeared, on the clock the offers use.

    Examples
    --------
    >>> gate = RatingGate(10.0, onset_s=100.0)
    >>> gate.offer(3, t_s=104.0), gate.offer(3, t_s=110.0), gate.n_early, gate.interaction_s
    (False, True, 1, 10.0)
    """

    def __init__(self, min_interaction_s: float, *, onset_s: float) -> None:
        self.min_interaction_s = checks.number("min_interaction_s", min_interaction_s, lo=0)
        self.onset_s = float(onset_s)
        self.n_early = 0
        self.rating: int | None = None
        self.interaction_s: float | None = None

    def offer(self, rating: int, *, t_s: float) -> bool:
        """Offer ``rating`` (0..5) at time ``t_s``: True if accepted (then the trial is over)."""
        if self.rating is not None:
            raise RuntimeError("RatingGate.offer: a rating was already accepted")
        if isinstance(rating, bool) or int(rating) != rating or not 0 <= rating <= 5:
            raise ValueError(f"rating={rating!r}: must be a whole number from 0 to 5")
        elapsed = float(t_s) - self.onset_s
        if elapsed < self.min_interaction_s:
            self.n_early += 1
            return False
        self.rating = int(rating)
        self.interaction_s = elapsed
        return True


@dataclass(frozen=True)
class RatingAnswer:
    rating: int
    key: str
    interaction_s: float
    n_early: int
    rotation_s: float
    yaw_deg: float
    pitch_deg: float
    onset_utc: str
    response_utc: str
    jnd_score: float | None = None


@dataclass(frozen=True)
class RatingTrial:
    trial: int
    n_trials: int
    entry: object
    light: str
    dummy: bool


def orbit(camera: Camera, yaw_deg: float, pitch_deg: float) -> Camera:
    """``camera`` rotated about its target: ``yaw_deg`` about its up axis, then ``pitch_deg`` about its right axis.

    Both meshes are drawn with the result (a synchronised viewpoint); lights named ``front`` /
    ``top-left`` turn with it (they are fixed to the camera).
    """
    basis = camera.basis()  # rows: right, up, back
    target = np.asarray(camera.target)
    offset = np.asarray(camera.position) - target
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)

    def rot(axis, angle):
        axis = axis / np.linalg.norm(axis)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)

    r = rot(basis[0], -pitch) @ rot(basis[1], yaw)
    return camera.replace(position=tuple(target + r @ offset), up=tuple(r @ basis[1]))


def initial_camera(protocol, reference, viewport_px) -> Camera:
    """The JND model's default camera for ``reference`` (:meth:`Camera.framing`) at the protocol's field of view."""
    bounds = reference.bounds()
    diagonal = float(np.linalg.norm(bounds[1] - bounds[0]))
    return Camera.framing(bounds, fov_deg=protocol.view.fov_deg,
                          distance=protocol.view.camera_distance_factor * diagonal, viewport_px=tuple(viewport_px))


class MeshCache:
    """The last few meshes read (a reference comes back every other trial or so)."""

    def __init__(self, size: int = 6) -> None:
        self._items = OrderedDict()
        self.size = size

    def get(self, path):
        key = str(path)
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        mesh = load_mesh(path)
        self._items[key] = mesh
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return mesh

    def pair(self, entry):
        ref = self.get(entry.reference_path)
        test = self.get(entry.stimulus_path)
        if ref.n_vertices != test.n_vertices or ref.faces.shape != test.faces.shape or \
                not np.array_equal(ref.faces, test.faces):
            raise JndlabError(f"{entry.stimulus_path}: must have the same vertices and faces as its reference "
                              f"{entry.reference_path} (noise moves vertices only), stimulus list line {entry.line}")
        return ref, test


# --------------------------------------------------------------------------- presenters


class SimulatedRatingPresenter:
    """Renders each pair offscreen and rates it with a :class:`SimulatedRater` on a virtual clock (module docstring)."""

    def __init__(self, protocol, rater: SimulatedRater, *, key: str, seed: int, transfer) -> None:
        self.protocol = protocol
        self.rater = rater
        self.key, self.seed = key, seed
        self.viewport_px = tuple(protocol.simulation.viewport_px)
        self.renderer = offscreen_renderer(protocol, transfer)
        self._scores: dict = {}
        self._timeline = utc_now()

    def rendering_info(self) -> dict:
        return {"target": "offscreen", "frame_px": list(self.renderer.size_px), "viewport_px": list(self.viewport_px),
                "gl_renderer": self.renderer.ctx.info.get("GL_RENDERER"), "clock": "virtual (simulated rater)"}

    def begin(self, **_) -> bool:
        return True

    def score(self, entry, reference, test, light: str) -> float:
        """Eq. (19) of the noise (the list's ``jnd_score`` if given), cached per stimulus and light."""
        if entry.jnd_score is not None:
            return float(entry.jnd_score)
        key = (str(entry.stimulus_path), light)
        if key not in self._scores:
            from jnd.profiler import Profiler
            from jnd.score import jnd_score

            res = self.protocol.display.resolution_px
            camera = initial_camera(self.protocol, reference, (res[0] // 2, res[1]))
            profiler = Profiler(reference, display=self.protocol.display.display(), camera=camera,
                                model=self.rater.model)
            which = "independent" if self.rater.score_light == "independent" else light
            self._scores[key] = jnd_score(profiler, test.vertices - reference.vertices, light=which).score
        return self._scores[key]

    def trial(self, reference, test, info: RatingTrial) -> RatingAnswer:
        s = self.protocol.session
        camera = initial_camera(self.protocol, reference, self.viewport_px)
        self.renderer.draw_pair(reference, test, camera, info.light)
        self.renderer.finish()
        score = self.score(info.entry, reference, test, info.light)
        rating = self.rater.rate(score, trial_rng(self.key, self.seed, STREAM_RATER, info.trial))
        self._timeline += timedelta(seconds=s.intertrial_s)
        gate = RatingGate(s.min_interaction_s, onset_s=0.0)
        t = self.rater.response_time_s
        while not gate.offer(rating, t_s=t):
            t += 1.0
        onset = self._timeline
        self._timeline += timedelta(seconds=gate.interaction_s)
        return RatingAnswer(rating, "simulated", gate.interaction_s, gate.n_early, 0.0, 0.0, 0.0, iso_utc(onset),
                            iso_utc(self._timeline), score)

    def end(self, state: str) -> None:
        pass

    def close(self) -> None:
        self.renderer.release()


class WindowRatingPresenter(WindowSession):
    """A person rating at a glfw window: mouse drags and arrow keys rotate, rating keys after ``min_interaction_s`` (module docstring).

    Parameters
    ----------
    clock : callable() -> seconds, optional
        The clock of the 10-second rule; default the window's (glfw) clock.
    (the others as :class:`experiments.screens.WindowSession`)
    """

    def __init__(self, protocol, transfer, *, windowed: bool, progress, hooks,
                 clock: Callable[[], float] | None = None) -> None:
        super().__init__(protocol, transfer, windowed=windowed, progress=progress, hooks=hooks)
        self.clock = clock if clock is not None else self.window.time_s

    def trial(self, reference, test, info: RatingTrial) -> RatingAnswer | None:
        s, v, k = self.protocol.session, self.protocol.view, self.keys
        rotation = {**{key: (-1, 0) for key in k.rotate_left}, **{key: (1, 0) for key in k.rotate_right},
                    **{key: (0, 1) for key in k.rotate_up}, **{key: (0, -1) for key in k.rotate_down}}
        camera0 = initial_camera(self.protocol, reference, self.viewport_px)
        while True:
            while (left := s.intertrial_s - (time.monotonic() - self._blank_since)) > 0:
                self.window.wait_events(min(left, 0.05))
            yaw = pitch = rotation_s = 0.0
            held: set[str] = set()
            self.renderer.draw_pair(reference, test, camera0, info.light)
            self.window.poll_events()  # discard keys pressed before the pair appears
            self.window.swap()
            onset_utc = utc_now()
            gate = RatingGate(s.min_interaction_s, onset_s=self.clock())
            self.progress("shown", {"trial": info.trial, "stimulus": info.entry.stimulus, "light": info.light})
            last = time.monotonic()
            paused = False
            drag_from = None  # cursor position of the last drag event, while a mouse button is held
            self.window.mouse_events()  # discard clicks made before the pair appears
            while True:
                events = self.window.wait_events(1 / 60 if (held or drag_from) else 0.05)
                now = time.monotonic()
                dt, last = now - last, now
                moved = False
                if held:
                    dyaw = sum(rotation[key][0] for key in held)
                    dpitch = sum(rotation[key][1] for key in held)
                    yaw = (yaw + dyaw * v.rotation_speed_deg_s * dt) % 360.0
                    pitch = max(-v.max_pitch_deg, min(v.max_pitch_deg, pitch + dpitch * v.rotation_speed_deg_s * dt))
                    moved = True
                for m in self.window.mouse_events():
                    if m.action == "press":
                        drag_from = (m.x_px, m.y_px)
                    elif m.action == "release":
                        drag_from = None
                    elif drag_from is not None:
                        # right drag turns the model right; up drag tilts it up (screen y grows downwards)
                        yaw = (yaw + (m.x_px - drag_from[0]) * v.mouse_deg_per_px) % 360.0
                        pitch = max(-v.max_pitch_deg,
                                    min(v.max_pitch_deg, pitch + (drag_from[1] - m.y_px) * v.mouse_deg_per_px))
                        drag_from = (m.x_px, m.y_px)
                        moved = True
                if held or drag_from is not None:
                    rotation_s += dt
                if moved:
                    self.renderer.draw_pair(reference, test, orbit(camera0, yaw, pitch), info.light)
                    self.window.swap()
                for e in events:
                    if e.key in rotation:
                        if e.action == "press":
                            held.add(e.key)
                        elif e.action == "release":
                            held.discard(e.key)
                        continue
                    if e.action != "press":
                        continue
                    if e.key in k.pause:
                        paused = True
                        break
                    rating = k.rating_of(e.key)
                    if rating is not None and gate.offer(rating, t_s=self.clock()):
                        response_utc = onset_utc + timedelta(seconds=gate.interaction_s)
                        self._blank()
                        return RatingAnswer(rating, e.key, gate.interaction_s, gate.n_early, rotation_s, yaw,
                                            pitch, iso_utc(onset_utc), iso_utc(response_utc))
                if paused or self.window.should_close:
                    break
            if self.window.should_close or not self._pause():
                return None
            self._blank()


# --------------------------------------------------------------------------- the engine


def schedule_list(schedule) -> list:
    """The schedule as the sidecar's ``trial_order``: ``[[entry index, light, dummy], ...]``."""
    return [[int(i), light, bool(d)] for i, light, d in schedule]


def check_rows(rows, schedule, entries, source) -> None:
    """Every logged row must be the trial the session's schedule puts there (trial, stimulus, light, dummy)."""
    if len(rows) > len(schedule):
        raise LogError(f"{source}: {len(rows)} trials logged but the session has {len(schedule)}")
    for k, row in enumerate(rows, start=1):
        i, light, dummy = schedule[k - 1]
        e = entries[i]
        if row["trial"] != k or row["stimulus"] != e.stimulus or row["light"] != light or row["dummy"] != int(dummy):
            raise LogError(f"{source}: line {k + 1}: trial {row['trial']!r} {row['stimulus']!r} under {row['light']!r} "
                           f"where the session's schedule has trial {k} {e.stimulus!r} under {light!r} (the log does "
                           "not belong to this protocol, participant and seed)")


def rating_row(k: int, entry, light: str, dummy: bool, answer: RatingAnswer) -> dict:
    """The TSV row of trial ``k`` (:data:`analysis.log_format.RATING_COLUMNS`)."""
    e = entry
    return {
        "trial": k, "dummy": int(dummy), "model": e.model, "reference": e.reference, "stimulus": e.stimulus,
        "noise_method": e.noise_method, "noise_level": e.noise_level, "direction": e.direction,
        "light": light, "rating": answer.rating, "response_key": answer.key,
        "interaction_s": answer.interaction_s, "n_early_keys": answer.n_early,
        "rotation_s": answer.rotation_s, "yaw_deg": answer.yaw_deg, "pitch_deg": answer.pitch_deg,
        "onset_utc": answer.onset_utc, "response_utc": answer.response_utc, "mrms": e.mrms,
        "jnd_score": answer.jnd_score if answer.jnd_score is not None else e.jnd_score,
    }


@dataclass
class RatingTrialRunner:
    """One rating trial: the pair of meshes, the rating, the row; called as ``trial(presenter, k)`` by
    :func:`experiments.lifecycle.run_trials`."""

    entries: tuple
    schedule: list
    meshes: "MeshCache"

    def __call__(self, presenter, k: int):
        i, light, dummy = self.schedule[k - 1]
        e = self.entries[i]
        reference, test = self.meshes.pair(e)
        answer = presenter.trial(reference, test, RatingTrial(k, len(self.schedule), e, light, dummy))
        if answer is None:
            return None
        return rating_row(k, e, light, dummy, answer), {"rating": answer.rating, "key": answer.key,
                                                        "interaction_s": answer.interaction_s}


def check_pairs(entries, schedule) -> None:
    """Every pair the session shows must be a noisy copy of its reference (the same vertex count and faces),
    checked before the first trial: found mid-session, a bad pair would stop it with a participant waiting."""
    shown = sorted({i for i, _, _ in schedule}, key=lambda i: (str(entries[i].reference_path), i))
    cache = MeshCache(size=2)  # grouped by reference: each mesh is read once
    for i in shown:
        cache.pair(entries[i])


def check_stimulus_files(protocol, schedule) -> None:
    """Every mesh the session shows must exist (before anything is written)."""
    entries = protocol.entries
    for i in sorted({i for i, _, _ in schedule}):
        for path in (entries[i].reference_path, entries[i].stimulus_path):
            if not path.is_file():
                listed = protocol.resolve(protocol.stimuli.list)
                raise JndlabError(f"{path}: no such mesh file (stimulus list {listed}, line {entries[i].line}; "
                                  f"`jndlab stimulus-set {listed} -o {listed} --overwrite` makes the noisy meshes, "
                                  "`make validation-stimuli` those of protocols/validation.toml)")


def check_same_stimuli(path, meta: dict, entries, schedule) -> None:
    """Refuse to continue a rating session whose meshes changed since it started (``meta``: its metadata, which
    holds every mesh's SHA-256): the trials logged and the ones to come would rate different files."""
    recorded = {s.get("index"): s for s in meta.get("stimuli") or []}
    for i in sorted({i for i, _, _ in schedule}):
        for key, file in (("reference_sha256", entries[i].reference_path), ("stimulus_sha256", entries[i].stimulus_path)):
            then = recorded.get(i, {}).get(key)
            now = file_sha256(file)
            if then != now:
                raise LogError(f"{path}: {file} changed since the session started (stimuli[{i}].{key}={then!r} in the "
                               f"sidecar, {now!r} now): restore it, or pass --new-session")


def new_metadata(ctx, *, schedule, lights, transfer_dict) -> dict:
    """jndlab's metadata of a new rating session (what :func:`experiments.lifecycle.base_sidecar` has, and the design)."""
    p = ctx.protocol
    sidecar = base_sidecar(ctx, transfer_dict=transfer_dict)
    sidecar.update({
        "stimulus_list_file": str(p.resolve(p.stimuli.list)),
        "stimulus_list_sha256": p.stimuli_sha256,
        "stimuli": [{"index": i, "model": e.model, "reference": e.reference, "stimulus": e.stimulus,
                     "noise_method": e.noise_method, "noise_level": e.noise_level, "direction": e.direction,
                     "mrms": e.mrms, "jnd_score": e.jnd_score, "reference_sha256": file_sha256(e.reference_path),
                     "stimulus_sha256": file_sha256(e.stimulus_path)} for i, e in enumerate(p.entries)],
        "lights": list(lights),
        "min_interaction_s": p.session.min_interaction_s,
        "n_dummy_trials": p.session.n_dummy_trials,
        "trial_order": schedule_list(schedule),
        "n_trials_planned": len(schedule),
        "n_trials_logged": 0,
        "view": {"camera": "jnd.display.Camera.framing of the reference", "fov_deg": p.view.fov_deg,
                 "camera_distance_factor": p.view.camera_distance_factor,
                 "rotation": "mouse drag or arrow keys (orbit about the bounding-box centre)",
                 "rotation_speed_deg_s": p.view.rotation_speed_deg_s, "max_pitch_deg": p.view.max_pitch_deg,
                 "mouse_deg_per_px": p.view.mouse_deg_per_px},
        "keys": {k: list(getattr(p.keys, k)) for k in ("ratings", "rotate_left", "rotate_right", "rotate_up",
                                                       "rotate_down", "start", "pause", "resume", "abort")},
        "history": [],
    })
    return sidecar


def run_rating(ctx) -> tuple[str, int, int, int]:
    """Run or resume a rating session; returns ``(state, n_logged, n_planned, n_run)``."""
    p, files = ctx.protocol, ctx.files
    lights = p.session.lights_of(ctx.session)
    schedule = rating_schedule(p.entries, lights, p.session.n_dummy_trials,
                               rng=rng_for(ctx.key, ctx.seed, STREAM_ORDER))
    if ctx.resumed and ctx.existing.meta.get("trial_order") != schedule_list(schedule):
        raise LogError(f"{files.json}: its trial_order is not the one this protocol, participant, session and seed give")
    check_stimulus_files(p, schedule)
    check_pairs(p.entries, schedule)
    transfer, transfer_dict = transfer_of(p)
    rows, recovered = read_logged(files, RATING_COLUMNS)
    check_rows(rows, schedule, p.entries, str(files.tsv))
    if not ctx.resumed:
        sidecar = new_sidecar(ctx, new_metadata(ctx, schedule=schedule, lights=lights, transfer_dict=transfer_dict),
                              columns=RATING_COLUMNS)
    else:
        sidecar = ctx.existing
        if sidecar.meta.get("stimulus_list_sha256") != p.stimuli_sha256:
            raise LogError(f"{files.json}: the stimulus list changed since the session started (sha256 "
                           f"{sidecar.meta.get('stimulus_list_sha256')!r} then, {p.stimuli_sha256!r} now)")
        check_same_display(files.json, sidecar.meta, transfer_dict)
        check_same_stimuli(files.json, sidecar.meta, p.entries, schedule)

    def make_presenter(hooks):
        if isinstance(ctx.observer, HumanObserver):
            return WindowRatingPresenter(p, transfer, windowed=ctx.windowed, progress=ctx.progress, hooks=hooks,
                                         clock=ctx.clock)
        return SimulatedRatingPresenter(p, ctx.observer, key=ctx.key, seed=ctx.seed, transfer=transfer)

    trial = RatingTrialRunner(p.entries, schedule, MeshCache())
    state, n_logged, n_run = run_trials(ctx, make_presenter, sidecar=sidecar, columns=RATING_COLUMNS,
                                        n_logged=len(rows), n_planned=len(schedule), recovered=recovered, trial=trial)
    return state, n_logged, len(schedule), n_run
