"""The CSF stimulus (paper §3.3.1, Fig. 4): a regular plane tilted by 20 deg with its central vertex displaced.

Geometry.  The plane is the regular (equilateral) triangular lattice of
:func:`stimuli.geometry.triangular_lattice`, centred on the model origin (the camera's target, see
:func:`stimuli.lab.stimulus_camera`), tilted back by ``tilt_deg`` about the horizontal axis
(:func:`stimuli.geometry.tilted_plane_basis`: in-plane axes ``U`` = model x, ``W``; normal ``N``).
Its side spans at least ``extent_deg`` of visual angle at the observer's eye
(``2 * viewing_distance_cm * tan(extent_deg / 2)`` cm in the plane; the lattice is rounded up to whole
columns and rows: 8.02 x 8.75 deg at 1.12 cpd, 8.05 x 8.11 deg at 16 cpd for 8 deg asked).  The paper says "regular
plane"; we choose the equilateral lattice because every face pair of it has the same in-plane cycle
(``sqrt(3) * edge``), so the density sets one frequency (up to foreshortening).

Displacement.  The central vertex moves by ``displacement`` (cm) along ``+N`` (towards the viewer's
side of the plane).  The reference is the same plane undisplaced; every one of its face pairs is
coplanar, so its contrast is 0 whatever the light.

Stimulus contrast (the paper leaves it open; our definition).  The largest Eq. (2) contrast over the
face pairs the displacement changes, i.e. the pairs the central vertex belongs to (its 6 spoke pairs
and the 6 pairs across its 1-ring edges, paper Fig. 8).  The pair that attains it is *the displaced
pair* (:attr:`CSFStimulus.pair`).  Contrast depends only on ``displacement / edge`` and the light, so
the displacement is solved (Brent's method, :func:`stimuli.geometry.solve_bracketed`) on a unit-edge patch, then scaled.

Light (our choice).  A white directional light fixed relative to the plane and the camera, in the
plane's horizontal cross-section: ``l = -sin(light_polar_deg) * U + cos(light_polar_deg) * N``, i.e.
``light_polar_deg`` (default 60 deg) from the plane's normal, coming from the observer's left.  The
undisplaced plane has luminance ``cos(light_polar_deg)`` (0.5 by default) everywhere.  With this
light the displaced pair is the 1-ring pair to the right of the vertex (the face tilting away from
the light against the flat face beyond it): in the reference its cycle runs horizontally from the
vertex to the lattice vertex ``sqrt(3) * edge`` to its right, so it is not foreshortened by the tilt (in
the test the displaced end has moved along ``N``, which the solved edge length accounts for), and any
contrast below 1 can be reached (the tilted face becomes black at contrast 1).

Frequency.  The frequency of the displaced pair in the *test* mesh (displacement included; the
displaced vertex is one end of its cycle, Eq. 10) is the commanded frequency: the edge length is
solved (Brent's method) so that the on-screen length of its cycle, projected by the camera
(:meth:`jnd.display.Camera.length_px`), is ``display.cycle_px(frequency_cpd)``.  The same pair in
the reference has a frequency that differs by less than 0.25 % for contrasts up to 0.5
(:attr:`CSFStimulus.reference_frequency_cpd`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jnd.display import Camera, Display
from jnd.mesh import Mesh

from . import geometry as geo
from .lab import LAB_DISPLAY, stimulus_camera

SCHEMA_VERSION = 1

#: Default tilt of the plane, degrees (§3.3.1).
TILT_DEG = 20.0
#: Default angle between the light and the plane's normal, degrees (our choice, module docstring).
LIGHT_POLAR_DEG = 60.0
#: Default visual angle of the plane's side, degrees (our choice).
EXTENT_DEG = 8.0


@dataclass(frozen=True, eq=False)
class CSFStimulus:
    """A CSF stimulus: reference and test planes, the camera and light to draw them with, and what was achieved.

    Attributes
    ----------
    reference, test : jnd.mesh.Mesh
        The undisplaced plane and the same plane with :attr:`vertex` displaced; same faces.
        Model units are cm.
    camera : jnd.display.Camera
        The camera both are drawn with (each in its half of the screen).
    display : jnd.display.Display
        Screen and observer distance the frequency refers to.
    light : (3,) float64
        Unit direction towards the light, model space (= camera space for this camera).
    frequency_cpd_commanded, frequency_cpd : float, cycles per degree
        Asked for, and achieved by the displaced pair of the test mesh.
    reference_frequency_cpd : float, cycles per degree
        The same pair in the reference mesh.
    contrast_commanded, contrast : float
        Asked for, and achieved (the stimulus contrast, module docstring) on the test mesh.
    displacement : float, model units (cm)
        How far :attr:`vertex` moved along :attr:`direction`.
    direction : (3,) float64
        The plane's unit normal ``N``.
    vertex : int
        The displaced (central) vertex.
    pair : (4,) int64
        The displaced pair ``(e0, e1, a, b)`` (face A ``(e0, e1, a)``, face B ``(e1, e0, b)``).
    pair_faces : (2,) int64
        Indices of its faces A and B in ``test.faces``.
    edge_length : float, model units (cm)
        Edge of the lattice's triangles.
    tilt_deg, light_polar_deg, extent_deg : float, degrees
        The geometry parameters used.
    """

    reference: Mesh
    test: Mesh
    camera: Camera
    display: Display
    light: np.ndarray
    frequency_cpd_commanded: float
    frequency_cpd: float
    reference_frequency_cpd: float
    contrast_commanded: float
    contrast: float
    displacement: float
    direction: np.ndarray
    vertex: int
    pair: np.ndarray
    pair_faces: np.ndarray
    edge_length: float
    tilt_deg: float
    light_polar_deg: float
    extent_deg: float

    kind = "csf"

    def to_dict(self) -> dict:
        """Metadata as plain JSON types (no geometry arrays)."""
        return {
            "schema_version": SCHEMA_VERSION,
            "kind": self.kind,
            "frequency_cpd_commanded": self.frequency_cpd_commanded,
            "frequency_cpd": self.frequency_cpd,
            "reference_frequency_cpd": self.reference_frequency_cpd,
            "contrast_commanded": self.contrast_commanded,
            "contrast": self.contrast,
            "displacement": self.displacement,
            "displacement_units": "cm",
            "direction": self.direction.tolist(),
            "light_model": self.light.tolist(),
            "vertex": self.vertex,
            "pair": self.pair.tolist(),
            "pair_faces": self.pair_faces.tolist(),
            "edge_length": self.edge_length,
            "tilt_deg": self.tilt_deg,
            "light_polar_deg": self.light_polar_deg,
            "extent_deg": self.extent_deg,
            "n_vertices": self.test.n_vertices,
            "n_faces": self.test.n_faces,
            "camera": self.camera.to_dict(),
            "display": self.display.to_dict(),
        }


def csf_light(light_polar_deg: float = LIGHT_POLAR_DEG, *, tilt_deg: float = TILT_DEG) -> np.ndarray:
    """The CSF stimulus' light (module docstring): (3,) unit vector towards the light, model space."""
    if not (np.isfinite(light_polar_deg) and 0.0 < light_polar_deg < 90.0):
        raise ValueError(f"light_polar_deg={light_polar_deg!r}: must be in (0, 90) degrees from the plane's normal")
    basis = geo.tilted_plane_basis(tilt_deg)
    t = np.deg2rad(light_polar_deg)
    return -np.sin(t) * basis[0] + np.cos(t) * basis[2]


def _plane(uw: np.ndarray, basis: np.ndarray, scale: float) -> np.ndarray:
    return scale * (uw[:, :1] * basis[0] + uw[:, 1:] * basis[1])


def _solve_unit_displacement(contrast: float, basis: np.ndarray, light: np.ndarray) -> tuple[float, np.ndarray]:
    """Displacement per unit edge giving the stimulus contrast, and the (unit-edge) displaced patch's target pair."""
    uw, faces, centre = geo.triangular_lattice(3, 3)
    base = _plane(uw, basis, 1.0)
    pairs, _ = geo.face_pairs(faces)
    around = pairs[geo.pairs_of_vertex(pairs, centre)]
    normal = basis[2]

    def contrasts(h: float) -> np.ndarray:
        v = base.copy()
        v[centre] += h * normal
        return geo.pair_contrasts(v, around, light)

    def excess(h: float) -> float:
        return float(contrasts(h).max()) - contrast

    if contrast == 0.0:
        h = 0.0
        probe = 1e-6  # the pair that leads as the displacement starts
    else:
        h = geo.bracket_and_solve(excess, 0.0, 1e-3, limit=8.0, xtol=1e-16, rtol=1e-13,
                                  error=f"contrast={contrast!r}: cannot be reached by displacing the central vertex")
        probe = h
    k = int(np.argmax(contrasts(probe)))
    target = around[k]
    # Express the target pair by its positions (unit edge, undisplaced), to find it in any lattice.
    return h, uw[target]


def _find_pair(pairs: np.ndarray, uw: np.ndarray, target_uw: np.ndarray, scale: float) -> int:
    """Index of the pair whose four vertices sit at ``scale * target_uw`` in the lattice ``uw``."""
    pos = uw[pairs]  # (p, 4, 2)
    d = np.abs(pos - scale * target_uw[None]).max(axis=(1, 2))
    k = int(np.argmin(d))
    if d[k] > 1e-9 * scale:
        raise AssertionError("the displaced pair was not found in the full lattice")  # pragma: no cover
    return k


def _check_arguments(frequency_cpd: float, contrast: float, tilt_deg: float, extent_deg: float,
                     display: Display) -> None:
    if not np.isfinite(frequency_cpd) or frequency_cpd <= 0:
        raise ValueError(f"frequency_cpd={frequency_cpd!r}: must be finite and > 0")
    if frequency_cpd > display.nyquist_cpd:
        raise ValueError(f"frequency_cpd={frequency_cpd!r}: above the screen's Nyquist limit {display.nyquist_cpd:.4g} cpd "
                         "(2 pixels per cycle)")
    if not np.isfinite(contrast) or not (0.0 <= contrast < 1.0):
        raise ValueError(f"contrast={contrast!r}: must be in [0, 1) (Michelson)")
    if not np.isfinite(tilt_deg) or not (0.0 <= tilt_deg <= 80.0):
        raise ValueError(f"tilt_deg={tilt_deg!r}: must be in [0, 80] degrees")
    if not np.isfinite(extent_deg) or not (0.0 < extent_deg <= 60.0):
        raise ValueError(f"extent_deg={extent_deg!r}: must be in (0, 60] degrees")


def _solve_edge(target_uw: np.ndarray, h_unit: float, basis: np.ndarray, camera: Camera, want_px: float) -> float:
    """Edge length (cm) at which the displaced pair's cycle (a -> b, displacement included) spans ``want_px``."""
    ends_uw = target_uw[2:]  # opposite vertices a, b, unit edge
    ends_unit = _plane(ends_uw, basis, 1.0)
    displaced_end = np.all(np.abs(ends_uw) < 1e-12, axis=1)  # which end is the central vertex
    ends_unit[displaced_end] += h_unit * basis[2]

    def px_error(edge: float) -> float:
        e = edge * ends_unit
        return float(camera.length_px(e[0], e[1])) - want_px

    guess = want_px / camera.focal_px * camera.distance / np.sqrt(3.0)
    return geo.bracket_and_solve(px_error, guess / 4.0, guess * 4.0, limit=guess * 4.0, rtol=1e-13,
                                 error=f"the CSF plane's edge for a {want_px:.4g}-pixel cycle is not within 4 times "
                                       "the pinhole guess")


def _lattice(edge: float, camera: Camera, frequency_cpd: float, extent_deg: float):
    """The plane's lattice (``triangular_lattice``) covering ``extent_deg`` at the camera's distance."""
    half_side = camera.distance * np.tan(np.deg2rad(extent_deg) / 2.0)
    half_columns = int(np.ceil(half_side / (edge * np.sqrt(3.0) / 2.0)))
    half_rows = int(np.ceil(half_side / edge))
    if min(half_columns, half_rows) < 3:
        raise ValueError(f"frequency_cpd={frequency_cpd!r}: too low for extent_deg={extent_deg!r} "
                         "(the plane needs at least 3 lattice columns and rows on each side of its centre)")
    return geo.triangular_lattice(half_columns, half_rows, edge)


def csf_stimulus(
    frequency_cpd: float,
    contrast: float,
    *,
    display: Display = LAB_DISPLAY,
    viewport_px: tuple[int, int] | None = None,
    tilt_deg: float = TILT_DEG,
    light_polar_deg: float = LIGHT_POLAR_DEG,
    extent_deg: float = EXTENT_DEG,
) -> CSFStimulus:
    """Build the CSF stimulus at ``frequency_cpd`` and stimulus contrast ``contrast`` (module docstring).

    Parameters
    ----------
    frequency_cpd : float, cycles per degree
        Frequency of the displaced pair; at most the screen's Nyquist limit
        (``display.nyquist_cpd``, 32.9 cpd in the lab) and such that the plane keeps at least 3
        lattice columns and rows on each side of the central vertex.
    contrast : float, Michelson
        Stimulus contrast in ``[0, 1)``; 0 gives a test identical to the reference.
    display : jnd.display.Display
        Default: the paper's lab display at 1 m (:data:`stimuli.lab.LAB_DISPLAY`).
    viewport_px : (int, int), optional
        Viewport of each stimulus; default half the screen (see :func:`stimuli.lab.stimulus_camera`).
    tilt_deg : float, degrees
        Tilt of the plane (paper: 20), in ``[0, 80]``.
    light_polar_deg : float, degrees
        Angle between the light and the plane's normal, in ``(0, 90)``.
    extent_deg : float, degrees
        Visual angle of the plane's side, in ``(0, 60]``.

    Returns
    -------
    CSFStimulus
    """
    frequency_cpd, contrast = float(frequency_cpd), float(contrast)
    tilt_deg, light_polar_deg, extent_deg = float(tilt_deg), float(light_polar_deg), float(extent_deg)
    _check_arguments(frequency_cpd, contrast, tilt_deg, extent_deg, display)
    light = csf_light(light_polar_deg, tilt_deg=tilt_deg)
    camera = stimulus_camera(display, viewport_px=viewport_px)
    basis = geo.tilted_plane_basis(tilt_deg)
    normal = basis[2]

    h_unit, target_uw = _solve_unit_displacement(float(contrast), basis, light)
    edge = _solve_edge(target_uw, h_unit, basis, camera, float(display.cycle_px(frequency_cpd)))
    uw, faces, centre = _lattice(edge, camera, frequency_cpd, extent_deg)
    ref_vertices = _plane(uw, basis, 1.0)
    test_vertices = ref_vertices.copy()
    displacement = h_unit * edge
    test_vertices[centre] += displacement * normal

    pairs, pair_faces = geo.face_pairs(faces)
    k = _find_pair(pairs, uw, target_uw, edge)
    pair = pairs[k]
    around = pairs[geo.pairs_of_vertex(pairs, centre)]
    achieved = float(geo.pair_contrasts(test_vertices, around, light).max())
    f_test = float(geo.pair_frequencies_cpd(test_vertices, pair[None], camera, display)[0])
    f_ref = float(geo.pair_frequencies_cpd(ref_vertices, pair[None], camera, display)[0])

    source = f"csf-stimulus(frequency_cpd={frequency_cpd:g}, contrast={contrast:g})"
    return CSFStimulus(
        reference=Mesh(ref_vertices, faces, source + ":reference"),
        test=Mesh(test_vertices, faces, source + ":test"),
        camera=camera,
        display=display,
        light=light,
        frequency_cpd_commanded=float(frequency_cpd),
        frequency_cpd=f_test,
        reference_frequency_cpd=f_ref,
        contrast_commanded=float(contrast),
        contrast=achieved,
        displacement=float(displacement),
        direction=normal.copy(),
        vertex=int(centre),
        pair=pair.copy(),
        pair_faces=pair_faces[k].copy(),
        edge_length=float(edge),
        tilt_deg=float(tilt_deg),
        light_polar_deg=float(light_polar_deg),
        extent_deg=float(extent_deg),
    )
