"""JND-driven simplification (paper §6.1): collapse edges cheapest first while the cost (Eq. 15) is <= 0.

The three steps and where they live:

- **cost** (:mod:`.cost`, :mod:`.edge_jnd`): Eq. (15) from the JNDs of the two endpoints along the
  edge, searched on the mesh as it is, and the new vertex of Eq. (17);
- **selection** (:mod:`.selection`, :mod:`.queue`): a priority queue of edges keyed by cost; the
  cheapest edge whose JNDs are current and whose collapse keeps the mesh a valid manifold is next;
- **apply** (:mod:`.apply`): the collapse, then the *influence set* of the new vertex (its closed
  1-ring and the vertices across its faces' outer edges, exactly the vertices whose JNDs a collapse
  changes) is marked out of date and its edges are queued again.

Updates are incremental: only the JNDs of influenced vertices are recomputed, and only when an edge
that needs them reaches the front of the queue.  The first queue order comes from coarse JNDs, with
:data:`ORDER_LIGHTS` lights of the light-independent pattern instead of ``n_lights`` and a wide visibility
band (:data:`ORDER_PRECISION`, 0.45: a coarse JND is proved invisible below the threshold 0.95, but may be
where the visibility has only reached 0.5): on the
once-subdivided buste.off only 3,896 of the 195,804 JNDs of a full first pass at 64 lights were ever
used, the others being out of date (a collapse nearby) before their edge reached the front, so the
first pass only orders the queue, at a fraction of the cost, and every edge gets its exact JNDs when
it first reaches the front and is queued again at its exact cost.  (The coarse pattern's ring of
lights is part of the full one's, where the least tolerant light almost always is
(:mod:`jnd.lighting`), so the order stays close to cheapest first.)  The band's width was chosen by
the evaluations of whole runs (coarse and exact, deterministic), precision 0.05 -> 0.2 -> 0.3 -> 0.45:
buste.off subdivided once 1.292 -> 1.184 -> 1.142 -> 1.111 M (7,371 -> 7,316 -> 7,307 -> 7,337
vertices left), horse.ply 2.143 -> 1.908 -> 1.841 -> 1.773 M, bimba.off 352 -> 315 -> 301 -> 292 k,
the 250k mesh of ``benchmarks/bench_simplify.py`` 11.42 -> 10.69 -> 10.47 -> 10.22 M: a coarser
order costs fewer searches, not more, as the exact JNDs and the tests correct it where it matters.
JNDs are computed in batches of
``SimplifyOptions.batch_size`` half-edges (one compiled, parallel call each): the queue is followed
until that many JNDs are missing, those are computed, and their edges are queued again at their new
costs.  Every collapse is made with current JNDs; the order departs from strict cheapest-first only
in that an edge whose cost fell since it was queued waits behind the edges queued below its old cost
(the paper's rule, "collapse every edge with c <= 0, stop when none is left", is kept exactly: the run
stops only when no valid edge with current JNDs and cost <= 0 is left).  An edge set aside (visible or
invalid) and queued again by a collapse nearby goes back at its last cost plus :data:`STALE_PENALTY`
(0.02), so that among edges of about the same cost those whose JNDs are current go first: Algorithm 1
finds a JND only to within its precision (visibility 0.95 +- 0.005, i.e. -0.9 % to +1.0 % of the
displacement where the contrast change grows linearly with it, Eq. 11 with beta = 3.6), which leaves
a cost ``c = 1 - (jnd_1 + jnd_2) / L`` uncertain by up to ``0.0097 * (1 - c)``, 0.019 at ``c = -1``.

An edge that is visible does not need its JNDs, only a proof that ``c > 0``, i.e. that they sum to
less than the edge's length ``L``.  The first-crossing search proves every displacement up to its
JND invisible, so a displacement shown visible by one exact evaluation bounds the JND from above
(:meth:`.edge_jnd.EdgeJnd.compute`'s ``test_at``).  So where an edge's last cost (the coarse one, or
the last before a collapse nearby) was above 0, its out-of-date halves are tested instead of searched:
each at its last JND plus half the slack the two left (summing to just under ``L``), or, when the
other half is current, halfway between its last JND and what the other leaves of ``L``.  Two proofs
(or a proof and a JND) that sum to less than ``L`` set the edge aside as visible (:mod:`.selection`);
a test that fails falls back to the search in the same call, and an edge whose bounds no longer sum
to less than ``L`` (a collapse changed the other half) has its bounded halves searched.  Measured on
the once-subdivided buste.off when the tests came in (coarse band 0.05 then): 202,274 searches before,
132,081 searches and 96,940 proofs after, 7,368 -> 7,371 vertices left (the collapse order differs
slightly: the batches differ).

Choices the paper leaves open, made here:

- **Light.** The light-independent mode by default: a simplified mesh is viewed interactively,
  with the light fixed to the camera and so moving relative to the model, and the minimum over
  lights is the conservative JND.  The camera and the search's upper bound are those of the
  original mesh (a tenth of its bounding-box diagonal) throughout, so that they do not drift with
  the geometry.  The JND along an edge is searched up to just short of the edge's length
  (:func:`.cost.edge_search_bound`).
- **Vertex placement.** Eq. (17) exactly.  Note that it minimises Eq. (16) along the edge but does
  not always put ``vn`` inside ``A ∩ B`` (Fig. 14): when the two JNDs differ, the endpoint with
  the larger JND may move up to about 1.21 times its JND (``(1 + r) / (1 + r**2)`` at
  ``r = jnd_2 / jnd_1 = sqrt(2) - 1``).  We follow the paper: clamping ``vn`` into ``A ∩ B`` was
  tried and gave a slightly *higher* score S against the original (bimba.off: 0.2775 vs 0.2730;
  spot.obj: 0.0765 vs 0.0730), so it is not offered.
- **Topology safety.** Boundaries are kept exactly, the link condition keeps the mesh a 2-manifold
  and no face may flip or degenerate (:mod:`.selection`).
- **Input.** The mesh must be edge- and vertex-manifold and consistently oriented (checked, with a
  one-line error otherwise).  Copies of a vertex at the same position are merged first
  (:func:`jnd.topology.build_topology`), and degenerate faces are dropped; the output is indexed like
  the merged vertices that remain (``SimplificationResult.vertex_ids``).
- **Target.** With a target vertex count, the run first goes to the JND stop; if more vertices
  remain than the target, collapses go on past it (edges with ``c > 0``, still cheapest first) until
  the target is reached; it stops at the target if that comes first.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

import checks

from ..display import Camera, Display
from ..errors import JndlabError
from ..lighting import DEFAULT_LIGHT_BAND, DEFAULT_N_LIGHTS, check_light_band
from ..mesh import Mesh
from ..perception import PerceptualModel
from ..profiler import Profiler
from ..roughness import boundary_vertices
from . import selection
from .checks import manifold_report
from .cost import EDGE_REACH, edge_cost
from .edge_jnd import EdgeJnd, profiler_search_settings
from .queue import EdgeQueue
from .state import MeshState

#: Half-edge JNDs computed per batch (see the module docstring).
DEFAULT_BATCH_SIZE = 512
#: Added to the queue key of an edge queued again with out-of-date JNDs (see the module docstring).
STALE_PENALTY = 0.02
#: A half-edge is tested at ``(1 - PROOF_MARGIN)`` of the edge's length left by its twin's JND (or bound), so that
#: the two sum to less than the length in floating point too.
PROOF_MARGIN = 1e-9
#: Lights of the coarse JNDs that give the first queue order in the light-independent mode.
ORDER_LIGHTS = 8
#: Precision (visibility band half-width) of the coarse JNDs: they only order the queue (module docstring).
ORDER_PRECISION = 0.45
#: JNDs per call while the first costs of every edge are computed (progress is reported per chunk).
_INITIAL_CHUNK = 1 << 15


@dataclass(frozen=True)
class SimplifyOptions:
    """Options of :func:`simplify`.

    Attributes
    ----------
    light : ``"independent"``, ``"front"``, ``"top-left"`` or (3,) float
        Light of the JNDs (default: the light-independent mode).
    n_lights : int
        Lights per vertex in the light-independent mode.
    target_vertices : int, optional
        Collapse until this many vertices remain, past the JND stop if needed.
    upper_bound : float, model units, optional
        Upper bound of the JND search (default: the Profiler's, a tenth of the original bounding-box diagonal).
    batch_size : int
        Half-edge JNDs computed per batch (larger: fewer calls, the order a little less strictly cheapest first).
    light_band : (float, float)
        Polar band of the light-independent lights, in units of alpha_bar (as :class:`jnd.profiler.Profiler`).
    """

    light: object = "independent"
    n_lights: int = DEFAULT_N_LIGHTS
    target_vertices: int | None = None
    upper_bound: float | None = None
    batch_size: int = DEFAULT_BATCH_SIZE
    light_band: tuple[float, float] = DEFAULT_LIGHT_BAND

    def __post_init__(self) -> None:
        check_light_band(self.light_band)
        checks.integer("n_lights", self.n_lights, lo=1)
        checks.integer("target_vertices", self.target_vertices, lo=4, allow_none=True)
        checks.number("upper_bound", self.upper_bound, lo=0, lo_open=True, allow_none=True)
        checks.integer("batch_size", self.batch_size, lo=1)


@dataclass(frozen=True)
class SimplifyProgress:
    """What a progress callback receives after every batch of JNDs.

    Attributes
    ----------
    stage : str
        ``"costs"`` while the first cost of every edge is computed, then ``"collapses"``.
    vertices : int
        Vertices left.
    collapses : int
    jnd_queries : int
        Half-edge JNDs computed so far.
    done, total : int
        In the ``"costs"`` stage: JNDs computed and to compute; afterwards ``collapses`` and the
        vertices of the input.
    """

    stage: str
    vertices: int
    collapses: int
    jnd_queries: int
    done: int
    total: int


ProgressCallback = Callable[[SimplifyProgress], None]


@dataclass(frozen=True, eq=False)
class SimplificationResult:
    """A simplified mesh and how it was obtained.

    Attributes
    ----------
    mesh : Mesh
    vertex_ids : (k,) int64
        For each output vertex, its index among the merged vertices of the input.
    vertices_before, vertices_after : int
        Merged (distinct) vertices of the input, vertices of the output.
    faces_before, faces_after : int
    collapses, jnd_queries, jnd_batches : int
        Edge collapses, half-edge JNDs searched and the batches they were computed in.
    jnd_proofs : int
        Half-edges shown visible below the length their twin left them by one evaluation, instead of a search
        (:mod:`.selection`).
    stopped : str
        ``"jnd"`` (no edge with cost <= 0 can be collapsed), ``"target"``, or ``"no valid collapse"``
        (with a target: no valid edge left).
    max_cost : float
        Largest cost of an edge collapsed (<= 0 unless a target forced more; NaN without collapses).
    seconds : float
    settings : dict
    """

    mesh: Mesh
    vertex_ids: np.ndarray
    vertices_before: int
    vertices_after: int
    faces_before: int
    faces_after: int
    collapses: int
    jnd_queries: int
    jnd_batches: int
    jnd_proofs: int
    stopped: str
    max_cost: float
    seconds: float
    settings: dict = field(default_factory=dict)

    @property
    def reduction(self) -> float:
        """Fraction of the vertices removed."""
        return 1.0 - self.vertices_after / self.vertices_before

    def summary(self) -> dict:
        return {
            "vertices_before": self.vertices_before,
            "vertices_after": self.vertices_after,
            "vertex_reduction": self.reduction,
            "faces_before": self.faces_before,
            "faces_after": self.faces_after,
            "collapses": self.collapses,
            "jnd_queries": self.jnd_queries,
            "jnd_batches": self.jnd_batches,
            "jnd_proofs": self.jnd_proofs,
            "stopped": self.stopped,
            "max_cost": self.max_cost,
            "seconds": self.seconds,
            "settings": self.settings,
        }


def check_manifold(topo, source: str) -> None:
    """Refuse (one-line error) a merged topology that is not manifold and consistently oriented."""
    report = manifold_report(Mesh(topo.positions, topo.faces, source))
    bad = {k: report[k] for k in ("nonmanifold_edges", "nonmanifold_vertices", "inconsistent_edges", "duplicate_faces")
           if report[k]}
    if bad:
        detail = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in bad.items())
        raise JndlabError(f"{source}: simplification needs a manifold, consistently oriented mesh ({detail})")


class Simplifier:
    """One mesh under JND-driven simplification; :meth:`run` goes to the JND stop or to a vertex count.

    Runs can be chained: ``run()`` stops at the JND stop, a later ``run(target_vertices=k)`` goes on
    from there (the "5 % more" mesh of the paper's Fig. 16 (b) without simplifying twice).

    Parameters
    ----------
    mesh : Mesh
        Edge- and vertex-manifold, consistently oriented triangle mesh.
    light, n_lights, upper_bound, batch_size
        As in :class:`SimplifyOptions`.
    display, camera, model : optional
        Viewing conditions and perceptual model (defaults as :class:`jnd.profiler.Profiler`); the
        camera is fixed from the original mesh.
    progress : callable, optional
        Called with a :class:`SimplifyProgress` after every batch of JNDs.
    """

    def __init__(self, mesh: Mesh, *, options: SimplifyOptions = SimplifyOptions(), display: Display | None = None,
                 camera: Camera | None = None, model: PerceptualModel | None = None,
                 progress: ProgressCallback | None = None) -> None:
        self._start = time.perf_counter()
        self.source = mesh.source
        self.options = options
        original = Profiler(mesh, display=display, camera=camera, model=model, light_band=options.light_band)
        topo = original.topology  # merged vertices, degenerate faces dropped
        check_manifold(topo, mesh.source)
        self.topology = topo
        self.display, self.camera, self.model = original.display, original.camera, original.model
        search = profiler_search_settings(original, light=options.light, n_lights=options.n_lights,
                                          upper_bound=options.upper_bound)
        self.search_settings = search
        self.jnd = EdgeJnd(self.display, self.camera, self.model, light=options.light, n_lights=options.n_lights,
                           settings=search)
        independent = isinstance(options.light, str) and options.light == "independent"
        self.order_jnd = (EdgeJnd(self.display, self.camera, self.model, light=options.light, n_lights=ORDER_LIGHTS,
                                  settings={**search, "precision": ORDER_PRECISION})
                          if independent and options.n_lights > ORDER_LIGHTS else None)
        self.state = MeshState.from_topology(topo, ~boundary_vertices(topo))
        self.queue = EdgeQueue.for_faces(topo.faces.shape[0])
        n, m = topo.positions.shape[0], topo.faces.shape[0]
        self.requests = np.empty(3 * m, dtype=np.int64)
        self.slot_of = np.full(3 * m, -1, dtype=np.int64)  # request index of a slot, within one delivery
        self.counters = np.zeros(4, dtype=np.int64)
        self.counters[selection.C_ALIVE] = self.state.n_alive
        self.stats = np.array([-np.inf])
        self.mark = np.zeros(n, dtype=np.int64)
        self.scratch = np.empty(n, dtype=np.int64)
        self.progress = progress
        self.batches = 0
        self.stopped = "jnd"
        self._initialised = False
        self._seconds = time.perf_counter() - self._start

    # ------------------------------------------------------------------ running

    def run(self, target_vertices: int | None = None) -> SimplificationResult:
        """Simplify to the JND stop, then (with ``target_vertices``) on to that many vertices; returns the result."""
        checks.integer("target_vertices", target_vertices, lo=4, allow_none=True)
        start = time.perf_counter()
        if not self._initialised:
            if self.order_jnd is not None:
                self._order_costs()
            self._queue_everything()
            self._initialised = True
        target = -1 if target_vertices is None else int(target_vertices)
        status = self._phase(jnd_phase=True, target=target)
        # The queue stops when its front costs more than 0, but an edge whose JNDs a collapse made out of
        # date waits at its last cost (less a penalty), which may have fallen below 0 meanwhile: before the
        # stop is declared every out-of-date JND is recomputed, and the phase goes on while that finds a
        # collapsible edge.  So the stop is the rule's (no edge left with cost <= 0 on the mesh as it is).
        while status != selection.TARGET_REACHED and self._refresh_stale():
            status = self._phase(jnd_phase=True, target=target)
        self.stopped = "jnd"
        if status == selection.TARGET_REACHED:
            self.stopped = "target"
        elif target >= 0 and self.counters[selection.C_ALIVE] > target:
            self._queue_everything()
            status = self._phase(jnd_phase=False, target=target)
            self.stopped = "target" if status == selection.TARGET_REACHED else "no valid collapse"
        self._seconds += time.perf_counter() - start
        return self.result()

    def _order_costs(self) -> None:
        """First queue keys: every edge's cost with ORDER_LIGHTS lights (see the module docstring)."""
        s = self.state
        f, k = np.nonzero(s.face_alive[:, None] & np.ones((1, 3), dtype=bool))
        u, v = s.faces[f, k], s.faces[f, (k + 1) % 3]
        keep = s.interior[u] & s.interior[v]
        # by source vertex, so that a chunk holds all of a vertex's edges: its state at d = 0 is prepared once
        # for all of them (edge_jnd), not once per chunk it appears in (1.65 edges per vertex and call in face
        # order on the subdivided buste.off)
        by_vertex = np.argsort(u[keep], kind="stable")
        f, k, u, v = f[keep][by_vertex], k[keep][by_vertex], u[keep][by_vertex], v[keep][by_vertex]
        jnd = np.empty(u.size)
        for c0 in range(0, u.size, _INITIAL_CHUNK):
            sl = slice(c0, c0 + _INITIAL_CHUNK)
            jnd[sl] = self.order_jnd.compute(s, u[sl], v[sl], guess=np.full(u[sl].size, np.inf))  # reach first
            self._report("costs", done=min(c0 + _INITIAL_CHUNK, u.size), total=u.size)
        key = u * np.int64(s.pos.shape[0]) + v
        srt = np.argsort(key)
        twin = srt[np.searchsorted(key[srt], v * np.int64(s.pos.shape[0]) + u)]
        length = np.linalg.norm(s.pos[v] - s.pos[u], axis=1)
        s.he_cost[f, k] = edge_cost(jnd, jnd[twin], length)
        s.he_jnd[f, k] = jnd  # out of date (he_stamp -1): a guess for the first tests and reach-first tries

    def _queue_everything(self) -> None:
        s, q = self.state, self.queue
        self.counters[selection.C_MARK] += 2
        selection.queue_all(s.faces, s.face_alive, s.vf_start, s.vf_count, s.pool, s.interior, s.he_cost,
                            *q.arrays(), self.counters[selection.C_MARK])

    def _refresh_stale(self) -> bool:
        """Recompute every out-of-date half-edge JND and queue its edge again; False when none was out of date."""
        s = self.state
        f, k = np.nonzero(s.face_alive[:, None] & np.ones((1, 3), dtype=bool))
        u, v = s.faces[f, k], s.faces[f, (k + 1) % 3]
        stale = (s.he_stamp[f, k] != s.stamp[u]) & s.interior[u] & s.interior[v]
        n = int(stale.sum())
        if n == 0:
            return False
        self.requests[:n] = (3 * f + k)[stale]
        self._deliver(n, stage="collapses")
        return True

    def _phase(self, *, jnd_phase: bool, target: int) -> int:
        s, q = self.state, self.queue
        first = not np.isfinite(s.he_cost).any()
        max_requests = self.requests.size if first else self.options.batch_size
        while True:
            status = selection.advance(
                *s.arrays(), s.interior, s.normals0, s.alive, s.stamp, s.he_jnd, s.he_stamp, s.he_cost, s.he_pending,
                s.he_exact, *q.arrays(), self.requests, max_requests, jnd_phase, target, self.counters, self.stats, self.mark,
                self.scratch, STALE_PENALTY)
            n_req = int(self.counters[selection.C_REQUESTS])
            if n_req:
                self._deliver(n_req, stage="costs" if first else "collapses", jnd_phase=jnd_phase)
                first = False
                max_requests = self.options.batch_size
                continue
            return status

    def _deliver(self, n_req: int, *, stage: str, jnd_phase: bool = True) -> None:
        s, q = self.state, self.queue
        req = self.requests[:n_req]
        # which requests need computing, and (JND phase) which are tested instead of searched (module docstring)
        computed, src, dst, guess, test_at = selection.plan(
            req, n_req, jnd_phase, s.pos, s.faces, s.face_alive, s.vf_start, s.vf_count, s.pool, s.interior, s.stamp,
            s.he_jnd, s.he_stamp, s.he_cost, s.he_exact, self.slot_of, PROOF_MARGIN)
        values = np.zeros(n_req)
        exact = np.ones(n_req, dtype=bool)
        idx = np.flatnonzero(computed)
        chunk = _INITIAL_CHUNK if stage == "costs" else idx.size
        for c0 in range(0, idx.size, max(chunk, 1)):
            sel = idx[c0:c0 + chunk]
            values[sel] = self.jnd.compute(s, src[sel], dst[sel], guess=guess[sel], test_at=test_at[sel])
            exact[sel] = ~self.jnd.last_proved
            if stage == "costs":
                self._report("costs", done=c0 + sel.size, total=idx.size)
        self.counters[selection.C_MARK] += 2
        selection.deliver(req, n_req, values, computed, exact, s.pos, s.faces, s.face_alive, s.vf_start, s.vf_count,
                          s.pool, s.interior, s.stamp, s.he_jnd, s.he_stamp, s.he_cost, s.he_pending, s.he_exact,
                          *q.arrays(), self.counters[selection.C_MARK], STALE_PENALTY)
        self.counters[selection.C_REQUESTS] = 0
        self.batches += 1
        if stage != "costs":
            self._report("collapses", done=int(self.counters[selection.C_COLLAPSES]),
                         total=int(self.topology.n_vertices))

    def _report(self, stage: str, *, done: int, total: int) -> None:
        if self.progress is not None:
            self.progress(SimplifyProgress(stage=stage, vertices=int(self.counters[selection.C_ALIVE]),
                                           collapses=int(self.counters[selection.C_COLLAPSES]),
                                           jnd_queries=self.jnd.queries, done=done, total=total))

    # ------------------------------------------------------------------ results

    def result(self) -> SimplificationResult:
        """The mesh as it is now and how it was obtained."""
        mesh, ids = self.state.mesh(f"{self.source} simplified")
        collapses = int(self.counters[selection.C_COLLAPSES])
        o = self.options
        settings = {
            "light": o.light if isinstance(o.light, str) else [float(x) for x in np.ravel(o.light)],
            "n_lights": int(o.n_lights),
            "upper_bound": float(self.search_settings["upper_bound"]),
            "visibility_threshold": float(self.search_settings["visibility_threshold"]),
            "precision": float(self.search_settings["precision"]),
            "search": self.search_settings["search"],
            "edge_reach": EDGE_REACH,
            "batch_size": int(o.batch_size),
            "camera": self.camera.to_dict(),
            "display": self.display.to_dict(),
        }
        return SimplificationResult(
            mesh=mesh, vertex_ids=ids, vertices_before=int(self.topology.n_vertices), vertices_after=int(ids.size),
            faces_before=int(self.topology.faces.shape[0]), faces_after=int(mesh.n_faces), collapses=collapses,
            jnd_queries=self.jnd.queries, jnd_batches=self.batches, jnd_proofs=self.jnd.proofs, stopped=self.stopped,
            max_cost=float(self.stats[0]) if collapses else float("nan"), seconds=self._seconds, settings=settings,
        )


def simplify(
    mesh: Mesh,
    *,
    options: SimplifyOptions = SimplifyOptions(),
    display: Display | None = None,
    camera: Camera | None = None,
    model: PerceptualModel | None = None,
    progress: ProgressCallback | None = None,
) -> SimplificationResult:
    """JND-driven simplification (§6.1): collapse edges cheapest first while the cost (Eq. 15) is <= 0.

    Parameters
    ----------
    mesh : Mesh
        Edge- and vertex-manifold, consistently oriented triangle mesh.
    options : SimplifyOptions
    display, camera, model : optional
        Viewing conditions and perceptual model (defaults as :class:`jnd.profiler.Profiler`); the
        camera is fixed from the original mesh.
    progress : callable, optional
        Called with a :class:`SimplifyProgress` after every batch of JNDs (``jnd`` draws nothing itself).

    Returns
    -------
    SimplificationResult
    """
    simplifier = Simplifier(mesh, options=options, display=display, camera=camera, model=model, progress=progress)
    return simplifier.run(options.target_vertices)
