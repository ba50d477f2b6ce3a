"""The paper's Fig. 16 as a measurement: the JND stop, 5 % more, and a geometric baseline at the same size.

``compare_simplifications`` simplifies a mesh three ways and scores each against the original:

- (a) the JND-driven simplification to its stop (:func:`jnd.simplification.simplify`);
- (b) the same run continued past the stop until ``extra_fraction`` (5 %) more of the input's
  vertices (rounded half up) are gone ("removing 5 % more vertices beyond the JND level", §6.1), still cheapest first;
- (c) the baseline at the vertex count of (a): the paper used Lindstrom & Turk's edge collapse.  The
  ``cgal`` bindings on PyPI (6.0.1) have no surface-mesh simplification (their modules stop at
  ``Polygon_mesh_processing`` without edge collapse, and ``Polyline_simplification_2`` is for
  polylines), so the baseline is MeshLab's quadric edge collapse (Garland & Heckbert error quadrics
  with optimal placement) through ``pymeshlab``: the same family, an edge collapse whose cost is a
  geometric error with no perceptual term, which is the contrast the paper draws.  It is run
  keeping the topology, the boundary and the normals (no flips), as our collapses do.

Each gets Eq. (19)'s score S against the original (:func:`jnd.simplification.simplification_score`:
every original vertex displaced to its closest point on the simplified surface, over its JND in that
direction; light-independent, ``S < 1`` = below the JND on average), the fraction of the original's
vertices whose own ratio is above 1 (displaced by more than their JND) and the 99th percentile of
those ratios, and the MRMS distance to the original (:func:`jnd.mrms.mrms`, relative to the
bounding-box diagonal).

``render_figure`` draws the original and the three side by side, flat-shaded with one camera and a
light fixed to it (the lab renderer, offscreen), as PNG bytes.
"""

from __future__ import annotations

import dataclasses

import io
from dataclasses import dataclass, field

import numpy as np

from jnd.errors import JndlabError
from jnd.mesh import Mesh
from jnd.mrms import mrms
from jnd.profiler import Profiler
from jnd.simplification import (
    SimplificationResult,
    Simplifier,
    SimplifyOptions,
    flipped_faces,
    manifold_report,
    simplification_score,
)

#: Fraction of the input's vertices removed past the JND stop for mesh (b).
EXTRA_FRACTION = 0.05
#: Labels of the three meshes, in the figure's order.
LABELS = ("jnd", "jnd_plus_5pct", "quadric")
TITLES = {"original": "original", "jnd": "(a) JND stop", "jnd_plus_5pct": "(b) 5 % beyond the JND stop",
          "quadric": "(c) quadric collapse, same size"}


@dataclass(frozen=True, eq=False)
class ComparedMesh:
    """One simplified mesh and its scores against the original."""

    label: str
    mesh: Mesh
    score: float
    score_at_bound: int
    above_jnd: float
    ratio_p99: float
    mrms: float
    mrms_stderr: float
    valid_manifold: bool
    flipped_faces: int
    details: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"label": self.label, "vertices": self.mesh.n_vertices, "faces": self.mesh.n_faces,
                "score": self.score, "score_vertices_at_bound": self.score_at_bound,
                "fraction_above_jnd": self.above_jnd, "ratio_p99": self.ratio_p99, "mrms": self.mrms,
                "mrms_stderr": self.mrms_stderr, "valid_manifold": self.valid_manifold,
                "flipped_faces": self.flipped_faces, **self.details}


@dataclass(frozen=True, eq=False)
class Comparison:
    original: Mesh
    meshes: tuple[ComparedMesh, ...]
    jnd_result: SimplificationResult
    beyond_result: SimplificationResult
    settings: dict
    camera: object = None

    def __getitem__(self, label: str) -> ComparedMesh:
        return {m.label: m for m in self.meshes}[label]

    def summary(self) -> dict:
        return {"schema_version": 1, "original": {"source": self.original.source,
                                                  "vertices": self.jnd_result.vertices_before,
                                                  "faces": self.jnd_result.faces_before},
                "meshes": {m.label: m.summary() for m in self.meshes}, "settings": self.settings}


def _load_pymeshlab():
    """pymeshlab, imported once numba has chosen its threading layer.

    pymeshlab ships its own, older TBB library.  numba chooses its threading layer at its first
    parallel call and tries TBB first: with pymeshlab's loaded by then, it warns that the version is
    too old (and falls back to OpenMP).  Starting numba's threads before the import avoids that.
    """
    from numba.np.ufunc.parallel import _launch_threads

    _launch_threads()
    try:
        import pymeshlab
    except ImportError:
        raise JndlabError("the quadric baseline needs pymeshlab: pip install 'jndlab[compare]'") from None
    return pymeshlab


def quadric_baseline(mesh: Mesh, n_vertices: int) -> Mesh:
    """MeshLab's quadric edge collapse of ``mesh`` to ``n_vertices`` vertices (see the module docstring).

    The filter takes a face count; for a mesh whose topology it keeps, faces and vertices are tied
    by Euler's formula, so the face count of the wanted vertex count is asked for, then corrected
    once by the difference if the filter stopped elsewhere.
    """
    pymeshlab = _load_pymeshlab()
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    euler = manifold_report(mesh)["euler_characteristic"]
    boundary = manifold_report(mesh)["boundary_edges"]
    faces_for = lambda nv: int(2 * nv - 2 * euler - boundary)  # noqa: E731  (V - E + F = chi, 3F = 2E - boundary)
    target = faces_for(n_vertices)
    out = None
    for _ in range(3):
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f))
        ms.apply_filter("meshing_decimation_quadric_edge_collapse", targetfacenum=max(target, 4), preserveboundary=True,
                        preservenormal=True, preservetopology=True, optimalplacement=True, autoclean=True)
        m = ms.current_mesh()
        out = Mesh(m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64), f"{mesh.source} quadric")
        if out.n_vertices == n_vertices:
            break
        target += 2 * (n_vertices - out.n_vertices)
    return out


def _scored(label: str, mesh: Mesh, original: Mesh, profiler: Profiler, *, light, n_lights: int, mrms_samples: int,
            seed: int, details: dict) -> ComparedMesh:
    s = simplification_score(profiler, mesh, light=light, n_lights=n_lights)
    ratio = s.ratio[np.isfinite(s.ratio)]
    d = mrms(original, mesh, n_samples=mrms_samples, seed=seed)
    return ComparedMesh(label=label, mesh=mesh, score=float(s.score), score_at_bound=int(s.n_at_bound),
                        above_jnd=float(np.mean(ratio > 1.0)), ratio_p99=float(np.quantile(ratio, 0.99)),
                        mrms=float(d.mrms), mrms_stderr=float(d.stderr),
                        valid_manifold=bool(manifold_report(mesh)["valid_manifold"]),
                        flipped_faces=int(flipped_faces(mesh, original).sum()), details=details)


def compare_simplifications(
    mesh: Mesh,
    *,
    options: SimplifyOptions = SimplifyOptions(),
    display=None,
    camera=None,
    model=None,
    extra_fraction: float = EXTRA_FRACTION,
    mrms_samples: int = 200_000,
    seed: int = 0,
    progress=None,
) -> Comparison:
    """Meshes (a), (b), (c) of the module docstring with their scores against ``mesh``."""
    simplifier = Simplifier(mesh, options=dataclasses.replace(options, target_vertices=None),
                            display=display, camera=camera, model=model, progress=progress)
    first = simplifier.run()
    extra = int(extra_fraction * first.vertices_before + 0.5)  # rounded half up
    target = max(first.vertices_after - extra, 4)
    beyond = simplifier.run(target_vertices=target)
    baseline = quadric_baseline(Mesh(simplifier.topology.positions, simplifier.topology.faces, mesh.source),
                                first.vertices_after)
    profiler = Profiler(mesh, display=simplifier.display, camera=simplifier.camera, model=simplifier.model,
                        light_band=options.light_band)
    kw = dict(light=options.light, n_lights=options.n_lights, mrms_samples=mrms_samples, seed=seed)
    meshes = (
        _scored("jnd", first.mesh, mesh, profiler, details={"stopped": first.stopped, "max_cost": first.max_cost},
                **kw),
        _scored("jnd_plus_5pct", beyond.mesh, mesh, profiler,
                details={"stopped": beyond.stopped, "max_cost": beyond.max_cost,
                         "removed_past_stop": first.vertices_after - beyond.vertices_after}, **kw),
        _scored("quadric", baseline, mesh, profiler,
                details={"method": "pymeshlab meshing_decimation_quadric_edge_collapse (preserve boundary, "
                                   "normals and topology; optimal placement)"}, **kw),
    )
    settings = {"extra_fraction": float(extra_fraction), "mrms_samples": int(mrms_samples), "seed": int(seed),
                "simplification": first.settings}
    return Comparison(original=mesh, meshes=meshes, jnd_result=first, beyond_result=beyond, settings=settings,
                      camera=simplifier.camera)


def figure_camera(camera, viewport_px: tuple[int, int]):
    """The simplification's camera (the one the JNDs were computed for), drawing into ``viewport_px``."""
    from dataclasses import replace

    return replace(camera, viewport_px=tuple(viewport_px))


def outward(mesh: Mesh) -> Mesh:
    """``mesh`` with its faces reversed if they wind inwards (negative signed volume), for display only."""
    v, f = mesh.vertices, mesh.faces
    volume = float(np.sum(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]]))))
    return Mesh(v, f[:, ::-1], mesh.source) if volume < 0 else mesh


def render_figure(comparison: Comparison, *, panel_px: tuple[int, int] = (600, 675), light="top-left") -> bytes:
    """PNG bytes: the original and meshes (a)-(c) side by side, flat-shaded, with their vertex count, S and MRMS.

    The camera is the one the JNDs were computed for (:func:`figure_camera`: what is invisible is
    invisible from there), with one light fixed to it; faces that wind inwards are reversed for the
    picture (:func:`outward`) so that the light falls on the outside.  Each picture is rendered at
    ``panel_px`` and all four are cropped alike to the original's projection (plus a 3 % margin).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from stimuli.render import Renderer

    w, h = panel_px
    camera = figure_camera(comparison.camera, (w, h))
    panels = [("original", comparison.original, None)] + [(m.label, m.mesh, m) for m in comparison.meshes]
    images = []
    try:
        renderer = Renderer.offscreen((w, h), samples=4, ambient=0.0)
    except Exception as exc:  # moderngl raises its own types when no EGL context can be made
        raise JndlabError(f"cannot create an offscreen OpenGL context (EGL): {exc}") from None
    try:
        for _, mesh, _ in panels:
            renderer.draw(outward(mesh), camera, light)
            images.append(renderer.read_image())
    finally:
        renderer.release()
    px, _ = camera.project_px(comparison.original.vertices[comparison.original.referenced_indices()])
    margin = 0.03 * max(w, h)
    x0, x1 = (int(np.clip(np.floor(px[:, 0].min() - margin), 0, w)), int(np.clip(np.ceil(px[:, 0].max() + margin), 0, w)))
    y0, y1 = (int(np.clip(np.floor(px[:, 1].min() - margin), 0, h)), int(np.clip(np.ceil(px[:, 1].max() + margin), 0, h)))
    images = [im[h - y1:h - y0, x0:x1] for im in images]  # window y is up, image rows go down
    cw, ch = x1 - x0, y1 - y0
    dpi = 100
    text_px = 80
    fig = plt.figure(figsize=(len(panels) * cw / dpi, (ch + text_px) / dpi), dpi=dpi, facecolor="black")
    try:
        for i, ((label, mesh, scored), image) in enumerate(zip(panels, images)):
            ax = fig.add_axes((i / len(panels), 0.0, 1 / len(panels), ch / (ch + text_px)))
            ax.imshow(image, interpolation="nearest")
            ax.set_axis_off()
            line = f"{mesh.n_vertices:,} vertices"
            if scored is not None:
                line += (f"\nS = {scored.score:.3f}, {100 * scored.above_jnd:.0f} % of vertices above 1"
                         f"\nMRMS = {scored.mrms:.2e}")
            fig.text((i + 0.5) / len(panels), 1.0 - 4 / (ch + text_px), f"{TITLES[label]}\n{line}", ha="center",
                     va="top", color="white", fontsize=9)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi, facecolor=fig.get_facecolor())
    finally:
        plt.close(fig)
    return buf.getvalue()
