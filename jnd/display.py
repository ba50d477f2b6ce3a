"""Display, observer and camera: the one place that converts centimetres, pixels, degrees and model units.

Every package uses this module: the JND model (frequency of a face pair, paper §3.2), the renderer
(view and projection matrices), and the stimuli (face-pair size for a commanded frequency).

Conventions
-----------
- Pixels per centimetre follow the paper's Eq. (5): ``ppcm = sqrt(rX**2 + rY**2) / s``.
- Cycles per degree follow Eq. (4) in its exact form,
  ``f = 2 * d_obs * tan(0.5 deg) / (n_px / ppcm)``: the screen length that one degree of visual
  angle spans at the screen centre, over the on-screen length of one cycle.  The paper also gives
  the small-angle form ``f ~= d_obs * pi / 180 / (n_px / ppcm)``; it differs from the exact form by
  a factor ``tan(0.5 deg) / (0.5 deg in rad) - 1 = 2.5e-5``.  We use the exact form.
- The camera is a pinhole with a vertical field of view, OpenGL conventions (looks down its -z axis,
  y up).  A world length becomes pixels by projecting both of its end points with the full
  perspective projection (paper §3.2, "applying the perspective projection to the opposing
  vertices"), foreshortening included.  The authors' C++ code (meshJND) instead divides the 3D
  length by the distance to the pair's midpoint and ignores foreshortening, and truncates the pixel
  count to an integer; we do neither (truncation makes the JND a step function of geometry).
- meshJND also evaluates the CSF at no less than 0.3 cpd; we evaluate Eq. 6 at the pair's own
  frequency, as the paper does.  It matters only below 0.3 cpd (a coarse mesh seen small: a twice
  subdivided icosphere under the default camera has pairs down to 0.17 cpd), where the CSF is an
  extrapolation anyway (it was measured from 1.12 to 16 cpd): csf(0.168) = 24.4 against
  csf(0.3) = 29.8, so such a pair's threshold is 22 % above meshJND's.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

import checks

CM_PER_INCH = 2.54

#: The paper's display (§3.3, §5.2): an Asus 23-inch 1920x1080 screen.
PAPER_RESOLUTION_PX = (1920, 1080)
PAPER_DIAGONAL_IN = 23.0
#: Observer distance of the validation study (§5.2) and of the JND profile by default.
DEFAULT_VIEWING_DISTANCE_CM = 50.0
#: Observer distance of the CSF and masking experiments (§3.3).
LAB_VIEWING_DISTANCE_CM = 100.0
#: Vertical field of view of the default camera (meshJND uses 0.3333*pi rad; we use exactly 60 deg).
DEFAULT_FOV_DEG = 60.0


@dataclass(frozen=True)
class Display:
    """A physical screen and where the observer sits.

    Parameters
    ----------
    resolution_px : (int, int)
        Horizontal and vertical resolution of the whole screen, pixels.
    diagonal_cm : float
        Length of the screen diagonal, cm.  Use :meth:`from_diagonal_in` for inches.
    viewing_distance_cm : float
        Distance from the observer's eyes to the screen, cm.
    """

    resolution_px: tuple[int, int] = PAPER_RESOLUTION_PX
    diagonal_cm: float = PAPER_DIAGONAL_IN * CM_PER_INCH
    viewing_distance_cm: float = DEFAULT_VIEWING_DISTANCE_CM

    def __post_init__(self) -> None:
        res = tuple(self.resolution_px)
        if len(res) != 2 or any(int(r) != r or r <= 0 for r in res):
            raise ValueError(f"resolution_px={self.resolution_px!r}: must be two positive integers (width, height)")
        object.__setattr__(self, "resolution_px", (int(res[0]), int(res[1])))
        checks.number("diagonal_cm", self.diagonal_cm, lo=0, lo_open=True, text=False)
        checks.number("viewing_distance_cm", self.viewing_distance_cm, lo=0, lo_open=True, text=False)

    @classmethod
    def from_diagonal_in(cls, diagonal_in: float, **kwargs) -> "Display":
        """A display whose diagonal is given in inches."""
        checks.number("diagonal_in", diagonal_in, lo=0, lo_open=True, text=False)
        return cls(diagonal_cm=float(diagonal_in) * CM_PER_INCH, **kwargs)

    def replace(self, **changes) -> "Display":
        return dataclasses.replace(self, **changes)

    @property
    def diagonal_in(self) -> float:
        return self.diagonal_cm / CM_PER_INCH

    @property
    def pixels_per_cm(self) -> float:
        """Eq. (5): ``sqrt(rX**2 + rY**2) / s`` (square pixels assumed)."""
        rx, ry = self.resolution_px
        return float(np.hypot(rx, ry) / self.diagonal_cm)

    @property
    def cm_per_degree(self) -> float:
        """Screen length spanned by one degree of visual angle at the screen centre, cm (``d_s`` of Eq. 4)."""
        return float(2.0 * self.viewing_distance_cm * np.tan(np.deg2rad(0.5)))

    @property
    def pixels_per_degree(self) -> float:
        return self.cm_per_degree * self.pixels_per_cm

    @property
    def nyquist_cpd(self) -> float:
        """Highest frequency the screen can show: one cycle per two pixels."""
        return self.pixels_per_degree / 2.0

    def cycles_per_degree(self, cycle_px) -> np.ndarray:
        """Eq. (4), exact form: the frequency of a pattern whose cycle spans ``cycle_px`` pixels.

        Parameters
        ----------
        cycle_px : array_like of float, pixels
            On-screen length of one cycle.  Values below 2 px (the screen's Nyquist limit) are
            treated as 2 px: a pattern finer than that cannot be displayed.

        Returns
        -------
        ndarray of float64, cycles per degree
        """
        px = np.maximum(np.asarray(cycle_px, dtype=np.float64), 2.0)
        return self.pixels_per_degree / px

    def cycles_per_degree_small_angle(self, cycle_px) -> np.ndarray:
        """Eq. (4), the paper's small-angle approximation ``d_obs * pi/180 / (n_px/ppcm)``."""
        px = np.maximum(np.asarray(cycle_px, dtype=np.float64), 2.0)
        return self.viewing_distance_cm * np.pi / 180.0 * self.pixels_per_cm / px

    def cycle_px(self, frequency_cpd) -> np.ndarray:
        """Inverse of :meth:`cycles_per_degree`: on-screen pixels of one cycle at ``frequency_cpd``."""
        f = np.asarray(frequency_cpd, dtype=np.float64)
        if np.any(~np.isfinite(f)) or np.any(f <= 0):
            raise ValueError(f"frequency_cpd={frequency_cpd!r}: must be finite and > 0")
        return self.pixels_per_degree / f

    def to_dict(self) -> dict:
        return {
            "resolution_px": list(self.resolution_px),
            "diagonal_cm": self.diagonal_cm,
            "diagonal_in": self.diagonal_in,
            "viewing_distance_cm": self.viewing_distance_cm,
            "pixels_per_cm": self.pixels_per_cm,
            "pixels_per_degree": self.pixels_per_degree,
        }


#: Segments per block in :meth:`Camera.segment_lengths_px`.
_SEGMENT_BLOCK = 1 << 16


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}={v.tolist()!r}: must be three finite numbers")
    n = np.linalg.norm(v)
    if n == 0:
        raise ValueError(f"{name}={v.tolist()!r}: must not be the zero vector")
    return v / n


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking at the model.

    Parameters
    ----------
    position : (3,) float, model units
        Centre of projection.
    target : (3,) float, model units
        Point the camera looks at (the view direction is ``target - position``).
    up : (3,) float
        Approximate up direction; orthogonalised against the view direction.
    fov_deg : float, degrees
        Vertical field of view.
    viewport_px : (int, int)
        Width and height of the image the camera draws into, pixels.  For two stimuli side by side
        on a 1920x1080 screen each viewport is 960x1080.
    near, far : float, model units
        Clip distances for rendering (they do not affect the JND).
    """

    position: tuple[float, float, float] = (0.0, 0.0, 1.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_deg: float = DEFAULT_FOV_DEG
    viewport_px: tuple[int, int] = PAPER_RESOLUTION_PX
    near: float | None = None
    far: float | None = None

    def __post_init__(self) -> None:
        for name in ("position", "target", "up"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name}={getattr(self, name)!r}: must be three finite numbers")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if not (0.0 < self.fov_deg < 180.0):
            raise ValueError(f"fov_deg={self.fov_deg!r}: must be in (0, 180) degrees")
        vp = tuple(self.viewport_px)
        if len(vp) != 2 or any(int(r) != r or r <= 0 for r in vp):
            raise ValueError(f"viewport_px={self.viewport_px!r}: must be two positive integers (width, height)")
        object.__setattr__(self, "viewport_px", (int(vp[0]), int(vp[1])))
        forward = np.subtract(self.target, self.position)
        if np.linalg.norm(forward) == 0:
            raise ValueError(f"target={self.target!r}: must differ from position={self.position!r}")
        if np.linalg.norm(np.cross(forward, self.up)) <= 1e-12 * np.linalg.norm(forward) * np.linalg.norm(self.up):
            raise ValueError(f"up={self.up!r}: must not be parallel to the view direction")
        dist = float(np.linalg.norm(forward))
        if self.near is None:
            object.__setattr__(self, "near", dist * 1e-3)
        if self.far is None:
            object.__setattr__(self, "far", dist * 1e3)
        if not (0 < self.near < self.far):
            raise ValueError(f"near={self.near!r}, far={self.far!r}: must satisfy 0 < near < far")

    @classmethod
    def framing(
        cls,
        bounds,
        *,
        fov_deg: float = DEFAULT_FOV_DEG,
        distance: float | None = None,
        viewport_px: tuple[int, int] = PAPER_RESOLUTION_PX,
    ) -> "Camera":
        """The default camera for a model: on the +z side of its bounding-box centre, looking down -z.

        Parameters
        ----------
        bounds : (2, 3) float, model units
            Bounding box ``[min_corner, max_corner]``.
        distance : float, model units, optional
            Camera distance to the box centre.  Default: the box diagonal, as in meshJND; with the
            default 60 deg field of view the whole model then fits in the viewport (the visible
            half-height at the centre is ``diagonal * tan(30 deg) = 0.58 * diagonal``, more than the
            bounding sphere's radius ``diagonal / 2``).
        """
        bounds = np.asarray(bounds, dtype=np.float64)
        if bounds.shape != (2, 3) or not np.all(np.isfinite(bounds)):
            raise ValueError("bounds: must be a finite (2, 3) array [min_corner, max_corner]")
        centre = bounds.mean(axis=0)
        diagonal = float(np.linalg.norm(bounds[1] - bounds[0]))
        if distance is None:
            distance = diagonal
        if not np.isfinite(distance) or distance <= 0:
            raise ValueError(f"distance={distance!r}: must be a finite camera distance > 0 (model units)")
        position = centre + np.array([0.0, 0.0, distance])
        return cls(
            position=tuple(position),
            target=tuple(centre),
            up=(0.0, 1.0, 0.0),
            fov_deg=fov_deg,
            viewport_px=viewport_px,
            near=max(distance - diagonal, distance * 1e-3) * 0.5,
            far=(distance + diagonal) * 2.0,
        )

    def replace(self, **changes) -> "Camera":
        return dataclasses.replace(self, **changes)

    @property
    def distance(self) -> float:
        """Distance from the camera to its target, model units."""
        return float(np.linalg.norm(np.subtract(self.target, self.position)))

    @property
    def aspect(self) -> float:
        return self.viewport_px[0] / self.viewport_px[1]

    @functools.cached_property
    def _view(self) -> np.ndarray:
        # Computed once per camera (the dataclass is frozen): stimulus builders project thousands
        # of times through the same camera.
        back = _unit(np.subtract(self.position, self.target), "position - target")
        right = np.cross(self.up, back)
        right /= np.linalg.norm(right)
        up = np.cross(back, right)
        view = np.eye(4)
        view[:3, :3] = np.stack([right, up, back])
        view[:3, 3] = -view[:3, :3] @ np.asarray(self.position)
        view.setflags(write=False)
        return view

    def basis(self) -> np.ndarray:
        """Rows: the camera's right, up and backward (+z) axes in model coordinates, (3, 3)."""
        return self._view[:3, :3].copy()

    def view_matrix(self) -> np.ndarray:
        """(4, 4) float64 model-to-eye matrix (column-vector convention: ``eye = V @ [x, 1]``)."""
        return self._view.copy()

    def projection_matrix(self) -> np.ndarray:
        """(4, 4) float64 OpenGL perspective projection (eye to clip coordinates)."""
        f = 1.0 / np.tan(np.deg2rad(self.fov_deg) / 2.0)
        n, fa = self.near, self.far
        proj = np.zeros((4, 4))
        proj[0, 0] = f / self.aspect
        proj[1, 1] = f
        proj[2, 2] = (fa + n) / (n - fa)
        proj[2, 3] = 2.0 * fa * n / (n - fa)
        proj[3, 2] = -1.0
        return proj

    def view_projection(self) -> np.ndarray:
        return self.projection_matrix() @ self.view_matrix()

    @property
    def focal_px(self) -> float:
        """Focal length in pixels: a length ``h`` at depth ``z`` in front of the camera spans ``h * focal_px / z`` px."""
        return self.viewport_px[1] / (2.0 * np.tan(np.deg2rad(self.fov_deg) / 2.0))

    def to_eye(self, points) -> np.ndarray:
        """Model coordinates (..., 3) to eye coordinates (..., 3); in front of the camera ``z < 0``."""
        p = np.asarray(points, dtype=np.float64)
        view = self._view
        return p @ view[:3, :3].T + view[:3, 3]

    def project_px(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Project model points to pixel coordinates of the viewport.

        Parameters
        ----------
        points : (..., 3) float, model units

        Returns
        -------
        px : (..., 2) float64, pixels
            Window coordinates, origin at the viewport's lower-left corner, y up (OpenGL).
        depth : (...,) float64, model units
            Distance in front of the camera along its view axis (``-z_eye``); points with
            ``depth <= 0`` are behind the camera and their ``px`` is meaningless.
        """
        eye = self.to_eye(points)
        depth = -eye[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = self.focal_px / depth
        w, h = self.viewport_px
        px = np.stack([w / 2.0 + eye[..., 0] * scale, h / 2.0 + eye[..., 1] * scale], axis=-1)
        return px, depth

    def length_px(self, p, q) -> np.ndarray:
        """On-screen length in pixels of the segments ``p -> q`` ((..., 3) each), with foreshortening.

        A segment with an end point behind the camera is given the length its 3D length would have
        at the larger of the two depths seen face-on (it is not on screen; any finite value keeps
        the model defined there).
        """
        (pp, dp), (pq, dq) = self.project_px(p), self.project_px(q)
        with np.errstate(invalid="ignore"):  # end points in the camera's plane project to infinity
            length = np.linalg.norm(pq - pp, axis=-1)
        behind = (dp <= 0) | (dq <= 0)
        if np.any(behind):
            depth = np.maximum(np.abs(dp), np.abs(dq))
            fallback = np.linalg.norm(np.asarray(q, float) - np.asarray(p, float), axis=-1) * self.focal_px / np.maximum(depth, 1e-300)
            length = np.where(behind, fallback, length)
        return length

    def segment_lengths_px(self, points, start, end, *, projected=None) -> np.ndarray:
        """:meth:`length_px` of the segments ``points[start] -> points[end]``, projecting each point once.

        The same arithmetic as ``length_px(points[start], points[end])`` (the projection is row by
        row, so projecting the points first and gathering gives the same numbers), without two
        projections per segment; the segments are done in blocks, so temporaries stay small.

        Parameters
        ----------
        points : (n, 3) float64, model units
        start, end : (s,) int arrays
            Indices into ``points``.
        projected : (px (n, 2), depth (n,)), optional
            ``project_px(points)`` if the caller has it already.

        Returns
        -------
        (s,) float64, pixels
        """
        pts = np.asarray(points, dtype=np.float64)
        px, depth = self.project_px(pts) if projected is None else projected
        start, end = np.asarray(start), np.asarray(end)
        out = np.empty(start.shape[0])
        for s in range(0, start.shape[0], _SEGMENT_BLOCK):
            i, j = start[s:s + _SEGMENT_BLOCK], end[s:s + _SEGMENT_BLOCK]
            with np.errstate(invalid="ignore"):  # end points in the camera's plane project to infinity
                length = np.linalg.norm(px[j] - px[i], axis=-1)
            dp, dq = depth[i], depth[j]
            behind = (dp <= 0) | (dq <= 0)
            if np.any(behind):
                d = np.maximum(np.abs(dp), np.abs(dq))
                fallback = np.linalg.norm(pts[j] - pts[i], axis=-1) * self.focal_px / np.maximum(d, 1e-300)
                length = np.where(behind, fallback, length)
            out[s:s + _SEGMENT_BLOCK] = length
        return out

    def to_dict(self) -> dict:
        return {
            "position": list(self.position),
            "target": list(self.target),
            "up": list(self.up),
            "fov_deg": self.fov_deg,
            "viewport_px": list(self.viewport_px),
            "near": self.near,
            "far": self.far,
        }


@dataclass(frozen=True)
class Viewing:
    """Everything the JND needs about how the mesh is seen: the display/observer and the camera."""

    display: Display = field(default_factory=Display)
    camera: Camera = field(default_factory=Camera)

    def frequency_cpd(self, p, q) -> np.ndarray:
        """Frequency of a face pair whose cycle runs from ``p`` to ``q`` (the two opposite vertices)."""
        return self.display.cycles_per_degree(self.camera.length_px(p, q))
