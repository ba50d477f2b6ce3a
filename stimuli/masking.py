"""The contrast-masking stimulus (paper §3.3.2, Fig. 6): a subdivided icosahedron with one vertex displaced.

Geometry.  The icosahedron subdivided ``subdivisions`` (paper: 3) times on the sphere
(:func:`stimuli.geometry.icosphere`, 642 vertices, 1280 faces), centred on the model origin (the
camera's target, :func:`stimuli.lab.stimulus_camera`).

Target pair (our choice; the paper only says "two adjacent faces").  The face pair whose shared edge
is nearest (by the direction of its midpoint) to the centre of the icosahedron's first face, i.e.
in the most regular part of the subdivided sphere, far from the 12 five-valent vertices.  The sphere
is rotated so that the pair *faces the camera*: the sum of its normals ``nA + nB`` points along
``+z``, at the camera, and their difference ``nA - nB`` along ``-x``, so that its cycle (the segment
between its opposite vertices) runs horizontally across the screen centre.  Its frame (used below):
``z`` along ``nA + nB``, ``x`` along ``nA - nB``, ``y = z x x`` (model ``-y``: down on the screen).

Size.  The radius is solved so that the target pair's frequency, projected by the camera
(:meth:`jnd.display.Camera.length_px`, Eq. 4), is ``frequency_cpd`` (paper: "about 2 cpd").
The target is among the largest pairs of the sphere: the 15 pairs within 10 deg of the view axis
are at 2.0-2.2 cpd (median 2.05) for the default 2 cpd; towards the limb foreshortening raises the
frequency (median 2.4 cpd within 45 deg).

The target pair dominates (our design, issue 13).  Displacing one vertex changes every face pair
that vertex belongs to (12 pairs for a vertex of valence 6); a simulated observer pools them as the
JND model does (the largest ``delta_c / T``), and a human sees them all.  For the threshold to
belong to the target pair, the target's contrast must change more than any other pair's.  Two
choices achieve it:

- The light (the mask).  Polar angle :data:`LIGHT_POLAR_DEG` (76 deg) from ``nA + nB`` and
  azimuth ``alpha`` from ``x`` towards ``-y``, with ``cos(alpha) = c / (tan(theta) * tan(phi / 2))``
  so that Eq. (3) gives the pair the contrast ``c = mask_contrast`` (``phi``: the angle between
  its normals, 5.39 deg here).  The light then grazes along the shared edge: the target's
  contrast changes fastest when the edge turns (``dc / d alpha = -c tan(alpha)``), much faster
  than the contrasts of pairs whose edges run 60 deg away.  A mask above
  ``tan(theta) * tan(phi / 2)`` (0.189 here; the paper's highest is 0.085) is reached with
  ``alpha = 0`` and a larger ``theta`` instead.  The target pair's faces have luminance
  ``cos(76 deg) = 0.24`` (Eq. 1).
- The displacement.  The end of the shared edge on the light's side (frame ``y < 0``: the upper
  end on screen) moves along the fixed direction :data:`DIRECTION_IN_PAIR_FRAME`,
  ``(-cos 20 deg, sin 20 deg, 0.02)`` normalised: across the shared edge towards ``b`` (turning
  the edge), a little along it towards the other end, and a little outwards.  It is not an end
  of the pair's cycle, so the pair's frequency does not change.

The constants were chosen by a search over 4,000 directions of each of the pair's four vertices and
over the light's polar angle (74-78 deg), maximising the margin by which the target dominates over
mask contrasts 0.8-1.25 times the paper's range and increments of 0.25-4 times the Eq. (8)
threshold (paper's model, and a model with another CSF and masking).  Measured there: the largest
contrast change among the other pairs is at most 0.98 times the target's
(:attr:`MaskingStimulus.neighbour_contrast_ratio`, logged with every trial), and by the model's
visibility ``delta_c / T`` (Eq. 8 at each pair's own mask contrast) the most visible other pair is
at most 0.82 times as visible as the target (bounded by ``tests/test_stimuli_masking.py``).  Outside that
range the target need not dominate: measured at an increment of 0.01, masks of 0.15, 0.2, 0.3 and 0.5 give
ratios of 1.03, 4.5, 5.7 and 1.01 (the ratio is logged with every trial, and ``jndlab fit`` counts the trials
where it is 1 or more).  The
previous design (light at ``alpha = 0``, the upper end of the edge raised along its normal) changed
neighbours 1.02-1.47 times as much as the target.

The displacement is solved (:func:`stimuli.geometry.bracket_and_solve`) so that the target pair's
contrast in the test is ``mask_contrast + delta_contrast``.  Large rises cannot be reached at every
mask contrast (the increment a vertex of the pair can give is bounded): asking for one raises a
``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import checks
from jnd.display import Camera, Display
from jnd.mesh import Mesh

from . import geometry as geo
from .lab import LAB_DISPLAY, PAPER_MASKING_FREQUENCY_CPD, stimulus_camera

SCHEMA_VERSION = 1

#: Subdivisions of the icosahedron (§3.3.2).
SUBDIVISIONS = 3

#: Polar angle of the light from the target pair's ``nA + nB``, degrees (module docstring).
LIGHT_POLAR_DEG = 76.0

#: Displacement direction in the target pair's frame ``(x, y, z)`` (module docstring), before normalising.
DIRECTION_IN_PAIR_FRAME = (-np.cos(np.deg2rad(20.0)), np.sin(np.deg2rad(20.0)), 0.02)


@dataclass(frozen=True, eq=False)
class MaskingStimulus:
    """A masking stimulus: reference and test spheres, camera and light, and what was achieved.

    Attributes
    ----------
    reference, test : jnd.mesh.Mesh
        The subdivided icosahedron and the same with :attr:`vertex` displaced.  Model units are cm.
    camera : jnd.display.Camera
    display : jnd.display.Display
    light : (3,) float64
        Unit direction towards the light, model space (= camera space for this camera).
    mask_contrast_commanded, mask_contrast : float
        Target pair contrast (Eq. 2) asked for, and achieved on the reference.
    delta_contrast_commanded, delta_contrast : float
        Rise of the target pair's contrast asked for, and achieved (test minus reference).
    contrast : float
        Target pair contrast on the test (``mask_contrast + delta_contrast``).
    max_delta_contrast : float
        Largest absolute contrast change over all pairs the displacement changes (the target's included).
    neighbour_contrast_ratio : float
        Largest absolute contrast change over the *other* pairs the displacement changes, over the
        target's ``delta_contrast`` (NaN when ``delta_contrast`` is 0); below 1 when the target
        pair dominates (module docstring).
    frequency_cpd_commanded, frequency_cpd, reference_frequency_cpd : float, cycles per degree
        Target pair frequency asked for, achieved on the test, and on the reference (equal: the
        displaced vertex is not an end of its cycle).
    displacement : float, model units (cm)
    direction : (3,) float64
        Unit displacement direction: :data:`DIRECTION_IN_PAIR_FRAME` in the target pair's frame (module
        docstring), nearly tangent to the surface, not the vertex normal.
    vertex : int
    pair : (4,) int64
        Target pair ``(e0, e1, a, b)``.
    pair_faces : (2,) int64
        Its faces A and B in ``test.faces``.
    radius : float, model units (cm)
        Circumradius of the subdivided icosahedron.
    light_polar_deg, light_azimuth_deg : float, degrees
        ``theta`` and ``alpha`` of the light in the target pair's frame (module docstring).
    dihedral_deg : float, degrees
        ``phi``: the angle between the target pair's normals in the reference.
    subdivisions : int
    """

    reference: Mesh
    test: Mesh
    camera: Camera
    display: Display
    light: np.ndarray
    mask_contrast_commanded: float
    mask_contrast: float
    delta_contrast_commanded: float
    delta_contrast: float
    contrast: float
    max_delta_contrast: float
    neighbour_contrast_ratio: float
    frequency_cpd_commanded: float
    frequency_cpd: float
    reference_frequency_cpd: float
    displacement: float
    direction: np.ndarray
    vertex: int
    pair: np.ndarray
    pair_faces: np.ndarray
    radius: float
    light_polar_deg: float
    light_azimuth_deg: float
    dihedral_deg: float
    subdivisions: int

    kind = "masking"

    def to_dict(self) -> dict:
        """Metadata as plain JSON types (no geometry arrays)."""
        return {
            "schema_version": SCHEMA_VERSION,
            "kind": self.kind,
            "mask_contrast_commanded": self.mask_contrast_commanded,
            "mask_contrast": self.mask_contrast,
            "delta_contrast_commanded": self.delta_contrast_commanded,
            "delta_contrast": self.delta_contrast,
            "contrast": self.contrast,
            "max_delta_contrast": self.max_delta_contrast,
            "neighbour_contrast_ratio": self.neighbour_contrast_ratio,
            "frequency_cpd_commanded": self.frequency_cpd_commanded,
            "frequency_cpd": self.frequency_cpd,
            "reference_frequency_cpd": self.reference_frequency_cpd,
            "displacement": self.displacement,
            "displacement_units": "cm",
            "direction": self.direction.tolist(),
            "light_model": self.light.tolist(),
            "vertex": self.vertex,
            "pair": self.pair.tolist(),
            "pair_faces": self.pair_faces.tolist(),
            "radius": self.radius,
            "light_polar_deg": self.light_polar_deg,
            "light_azimuth_deg": self.light_azimuth_deg,
            "dihedral_deg": self.dihedral_deg,
            "subdivisions": self.subdivisions,
            "n_vertices": self.test.n_vertices,
            "n_faces": self.test.n_faces,
            "camera": self.camera.to_dict(),
            "display": self.display.to_dict(),
        }


def _oriented_sphere(subdivisions: int):
    """Unit icosphere rotated so that its target pair faces ``+z`` (module docstring), with its pairs."""
    v, f = geo.icosphere(subdivisions)
    pairs, pair_faces = geo.face_pairs(f)
    ico_v, ico_f = geo.icosahedron()
    centre_dir = ico_v[ico_f[0]].mean(axis=0)
    centre_dir /= np.linalg.norm(centre_dir)
    mid = v[pairs[:, 0]] + v[pairs[:, 1]]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    k = int(np.argmax(np.round(mid @ centre_dir, 12)))
    na, nb = geo.pair_normals(v, pairs[k][None])
    z = (na[0] + nb[0]) / np.linalg.norm(na[0] + nb[0])
    x = (na[0] - nb[0]) / np.linalg.norm(na[0] - nb[0])
    new_x = -x
    rot = np.stack([new_x, np.cross(z, new_x), z])  # rows: old coordinates of the new axes
    return v @ rot.T, f, pairs, pair_faces, k


def _check_arguments(mask_contrast: float, delta_contrast: float, frequency_cpd: float) -> None:
    if not np.isfinite(mask_contrast) or not (0.0 < mask_contrast < 1.0):
        raise ValueError(f"mask_contrast={mask_contrast!r}: must be in (0, 1) (Michelson)")
    checks.number("delta_contrast", delta_contrast, lo=0, text=False)
    if mask_contrast + delta_contrast >= 1.0:
        raise ValueError(f"delta_contrast={delta_contrast!r}: mask_contrast + delta_contrast must be < 1 "
                         f"(mask_contrast={mask_contrast!r})")
    checks.number("frequency_cpd", frequency_cpd, lo=0, lo_open=True, text=False)


def _solve_radius(unit: np.ndarray, pair: np.ndarray, camera: Camera, display: Display, frequency_cpd: float) -> float:
    """Radius (cm) at which the target pair's cycle spans the commanded frequency's pixels."""
    want_px = float(display.cycle_px(frequency_cpd))
    ends = unit[pair[2:]]

    def px_error(radius: float) -> float:
        return float(camera.length_px(radius * ends[0], radius * ends[1])) - want_px

    hi = 0.5 * camera.distance
    return geo.bracket_and_solve(px_error, 0.0, hi, limit=hi, rtol=1e-13,
                                 error=f"frequency_cpd={frequency_cpd!r}: too low for a sphere that fits in front of "
                                       "the camera")


def pair_frame(vertices: np.ndarray, pair: np.ndarray) -> tuple[np.ndarray, float]:
    """The target pair's frame (rows ``x, y, z``; module docstring) and its dihedral ``phi`` (radians)."""
    na, nb = (n[0] for n in geo.pair_normals(vertices, pair[None]))
    z = (na + nb) / np.linalg.norm(na + nb)
    x = (na - nb) / np.linalg.norm(na - nb)
    phi = 2.0 * np.arctan2(np.linalg.norm(na - nb), np.linalg.norm(na + nb))
    return np.stack([x, np.cross(z, x), z]), float(phi)


def mask_light(mask_contrast: float, frame: np.ndarray, phi: float) -> tuple[np.ndarray, float, float]:
    """Unit light giving the target pair Eq. (3) contrast ``mask_contrast``; with its polar and azimuth angles (rad).

    Polar angle :data:`LIGHT_POLAR_DEG`, azimuth from ``x`` towards ``-y`` solving Eq. (3); a mask
    too high for that polar angle gets azimuth 0 and the polar angle that reaches it.
    """
    x, y, z = frame
    theta = np.deg2rad(LIGHT_POLAR_DEG)
    cos_alpha = mask_contrast / (np.tan(theta) * np.tan(phi / 2.0))
    if cos_alpha <= 1.0:
        alpha = float(np.arccos(cos_alpha))
    else:
        alpha, theta = 0.0, float(np.arctan(mask_contrast / np.tan(phi / 2.0)))
    light = np.cos(theta) * z + np.sin(theta) * (np.cos(alpha) * x - np.sin(alpha) * y)
    return light / np.linalg.norm(light), float(theta), alpha


def _solve_displacement(ref_vertices, vertex, direction, pair, light, target_rise, *, radius, what) -> float:
    """Displacement (cm) of ``vertex`` along ``direction`` that raises the target pair's contrast by ``target_rise``."""
    if target_rise == 0.0:
        return 0.0
    start = float(geo.pair_contrasts(ref_vertices, pair[None], light)[0])

    def excess(h: float) -> float:
        v = ref_vertices.copy()
        v[vertex] += h * direction
        return float(geo.pair_contrasts(v, pair[None], light)[0]) - start - target_rise

    return geo.bracket_and_solve(excess, 0.0, 1e-4 * radius, limit=radius, xtol=1e-16, rtol=1e-13, error=what)


def masking_stimulus(
    mask_contrast: float,
    delta_contrast: float,
    *,
    display: Display = LAB_DISPLAY,
    frequency_cpd: float = PAPER_MASKING_FREQUENCY_CPD,
    viewport_px: tuple[int, int] | None = None,
    subdivisions: int = SUBDIVISIONS,
) -> MaskingStimulus:
    """Build the masking stimulus with target-pair mask contrast ``mask_contrast`` raised by ``delta_contrast``.

    Parameters
    ----------
    mask_contrast : float, Michelson
        Contrast of the target pair in the reference, in ``(0, 1)``.
    delta_contrast : float, Michelson
        Rise of that contrast in the test, ``>= 0`` and with ``mask_contrast + delta_contrast < 1``.
    display : jnd.display.Display
        Default: the paper's lab display at 1 m.
    frequency_cpd : float, cycles per degree
        Frequency of the target pair (paper: about 2).
    viewport_px : (int, int), optional
        Viewport of each stimulus; default half the screen.
    subdivisions : int
        Subdivisions of the icosahedron (paper: 3).

    Returns
    -------
    MaskingStimulus
    """
    mask_contrast, delta_contrast, frequency_cpd = float(mask_contrast), float(delta_contrast), float(frequency_cpd)
    _check_arguments(mask_contrast, delta_contrast, frequency_cpd)
    camera = stimulus_camera(display, viewport_px=viewport_px)
    unit, faces, pairs, pair_faces, k = _oriented_sphere(subdivisions)
    pair = pairs[k]
    radius = _solve_radius(unit, pair, camera, display, frequency_cpd)
    ref_vertices = radius * unit
    f_ref = float(geo.pair_frequencies_cpd(ref_vertices, pair[None], camera, display)[0])

    frame, phi = pair_frame(ref_vertices, pair)
    light, theta, alpha = mask_light(mask_contrast, frame, phi)
    achieved_mask = float(geo.pair_contrasts(ref_vertices, pair[None], light)[0])

    # The end of the shared edge on the light's side (frame y < 0), along the fixed frame direction.
    e0, e1 = int(pair[0]), int(pair[1])
    vertex = e0 if ref_vertices[e0] @ frame[1] <= ref_vertices[e1] @ frame[1] else e1
    direction = np.asarray(DIRECTION_IN_PAIR_FRAME) @ frame
    direction /= np.linalg.norm(direction)
    h = _solve_displacement(ref_vertices, vertex, direction, pair, light, delta_contrast, radius=radius,
                            what=f"delta_contrast={delta_contrast!r}: cannot be reached by displacing a vertex of the "
                                 f"target pair by up to the radius (mask_contrast={mask_contrast!r})")
    test_vertices = ref_vertices.copy()
    test_vertices[vertex] += h * direction
    contrast = float(geo.pair_contrasts(test_vertices, pair[None], light)[0])
    around = pairs[geo.pairs_of_vertex(pairs, vertex)]
    change = np.abs(geo.pair_contrasts(test_vertices, around, light) - geo.pair_contrasts(ref_vertices, around, light))
    others = change[~np.all(around == pair, axis=1)]
    rise = contrast - achieved_mask
    f_test = float(geo.pair_frequencies_cpd(test_vertices, pair[None], camera, display)[0])

    source = f"masking-stimulus(mask_contrast={mask_contrast:g}, delta_contrast={delta_contrast:g})"
    return MaskingStimulus(
        reference=Mesh(ref_vertices, faces, source + ":reference"),
        test=Mesh(test_vertices, faces, source + ":test"),
        camera=camera,
        display=display,
        light=light,
        mask_contrast_commanded=mask_contrast,
        mask_contrast=achieved_mask,
        delta_contrast_commanded=delta_contrast,
        delta_contrast=rise,
        contrast=contrast,
        max_delta_contrast=float(change.max()),
        neighbour_contrast_ratio=float(others.max() / rise) if rise > 0 else float("nan"),
        frequency_cpd_commanded=frequency_cpd,
        frequency_cpd=f_test,
        reference_frequency_cpd=f_ref,
        displacement=float(h),
        direction=direction,
        vertex=vertex,
        pair=pair.copy(),
        pair_faces=pair_faces[k].copy(),
        radius=float(radius),
        light_polar_deg=float(np.rad2deg(theta)),
        light_azimuth_deg=float(np.rad2deg(alpha)),
        dihedral_deg=float(np.rad2deg(phi)),
        subdivisions=int(subdivisions),
    )
