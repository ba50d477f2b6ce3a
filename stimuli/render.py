"""The flat-shading renderer: moderngl, offscreen (EGL) or in a :class:`stimuli.window.Window`, one code path.

Pipeline (every frame, whatever the target)

1. **Scene pass** into a float framebuffer (RGBA32F, optional multisampling, depth test): each face
   gets the linear luminance of Eq. (1), ``L = ambient + (1 - ambient) * max(l . n, 0)`` with its
   own unit normal ``n`` (computed in float64 on the CPU; the mesh is de-indexed so that a face's
   three corners carry its normal) and the white directional light ``l`` (unit, towards the
   light, model space).  Empty pixels get the ``background`` level.  ``ambient`` and
   ``background`` are 0 by default, so the luminance is exactly Eq. 1.  Multisampled frames are
   resolved (averaged) into the single-sample float texture that :meth:`Renderer.read_luminance` reads.
2. **Encode pass**: a full-screen triangle turns linear light into display codes through the
   transfer (gamma or measured calibration, :mod:`stimuli.transfer`), with optional ordered
   dithering in the luminance domain, into the output: an offscreen 8-bit (``RGBA8``) or 10-bit
   (16-bit storage, 1023 levels) texture, an unquantised float texture (``output_bits=None``, for
   tests), or the window's back buffer.
3. **Face-id pass**, only when asked (:meth:`Renderer.read_face_ids`): the last frame's meshes are
   drawn again, same vertex shader (``invariant gl_Position``), writing each pixel's face index
   and slot, optionally for a sub-region at a multiple of the resolution (to measure small faces).

Cameras are :class:`jnd.display.Camera`: their ``view_projection()`` is the model-view-projection
matrix, unchanged.  :meth:`Renderer.draw_pair` draws the reference in the left half of the frame and
the test in the right half with one camera whose ``viewport_px`` is half the frame.

Image arrays returned by the ``read_*`` methods have row 0 at the *top* (image/PNG convention).
Window coordinates (``region_px``, :meth:`jnd.display.Camera.project_px`) have their origin at the
bottom-left, y up (OpenGL); the pixel at window coordinates ``(x, y)`` is array element
``[H - 1 - floor(y), floor(x)]``.  The right half's window x is its viewport x plus ``W / 2``.

GL objects (programs, framebuffers, the dither and transfer textures) are created once per renderer;
meshes are uploaded once and kept in a small cache keyed by identity (:class:`jnd.mesh.Mesh` is
immutable), so drawing a new stimulus per trial compiles nothing and uploads only new meshes.
"""

from __future__ import annotations

import functools
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from importlib import resources

import moderngl
import numpy as np

from jnd.display import Camera
from jnd.lighting import resolve_light
from jnd.mesh import Mesh

from .geometry import face_normals
from .transfer import Calibration, GammaTransfer, bayer_thresholds, max_code

#: Meshes kept on the GPU by identity (the two meshes of a pair, a few trials' worth).
MESH_CACHE_SIZE = 8
#: float32 represents face indices exactly below this.
MAX_FACES = 1 << 24
#: Cells of the encode shader's index from luminance to the bracket of codes it searches.
INDEX_CELLS = 4096
#: Largest face-id read-back, in samples (keeps a region at a high scale within memory).
MAX_ID_SAMPLES = 64 * 1024 * 1024


def _shader(name: str) -> str:
    return resources.files(__package__).joinpath("shaders", name).read_text(encoding="utf-8")


def _size(value, name: str) -> tuple[int, int]:
    try:
        w, h = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r}: must be two positive integers (width, height)") from None
    if int(w) != w or int(h) != h or w <= 0 or h <= 0:
        raise ValueError(f"{name}={value!r}: must be two positive integers (width, height)")
    return int(w), int(h)


def _level(value: float, name: str, *, upper_open: bool = False) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0.0 or v > 1.0 or (upper_open and v >= 1.0):
        raise ValueError(f"{name}={value!r}: must be in [0, 1{')' if upper_open else ']'} (linear luminance)")
    return v


def _code_index(table: np.ndarray, cells: int = INDEX_CELLS) -> np.ndarray:
    """For luminance ``i / cells`` (i = 0..cells): the largest code ``c <= N - 1`` with ``table[c] <= i / cells``.

    Computed on the float32 table and grid the shader compares, (cells + 1,) float32 (small integers, exact).
    """
    grid = (np.arange(cells + 1, dtype=np.float32) / np.float32(cells)).astype(np.float32)
    c0 = np.searchsorted(table.astype(np.float32), grid, side="right") - 1
    return np.clip(c0, 0, table.size - 2).astype(np.float32)


def _make_current(ctx) -> None:
    """Make ``ctx`` the current GL context, and leave it so.

    (moderngl's ``with ctx`` is not used: on leaving, glcontext restores the context that was current when ``ctx``
    was *created*, for a standalone context none at all, so a ``with`` would leave the caller without one.)
    """
    ctx.__enter__()


def _in_context(method):
    """Run a GL method with its object's context current: GL calls go to whatever context is current, so a second
    renderer, a window or a probe context made since would otherwise receive them (a review found a renderer reading
    all-zero codes after another was created)."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        _make_current(self.ctx)
        return method(self, *args, **kwargs)
    return wrapper


@dataclass(frozen=True, eq=False)
class FaceIds:
    """What each pixel (or sample) of a frame shows.

    Attributes
    ----------
    face : (h, w) int64
        Face index into the drawn mesh's ``faces``; -1 for background.  Row 0 at the top.
    slot : (h, w) int64
        0 for the reference (left half, or the only mesh of :meth:`Renderer.draw`), 1 for the test
        (right half); -1 for background.
    region_px : (int, int, int, int)
        ``(x0, y0, width, height)`` of the frame region covered, window coordinates (y up).
    scale : int
        Samples per pixel along each axis.
    """

    face: np.ndarray
    slot: np.ndarray
    region_px: tuple[int, int, int, int]
    scale: int

    def sample_xy(self) -> np.ndarray:
        """Window coordinates (x, y up) of every sample's centre, ``(h, w, 2)`` float64, pixels."""
        x0, y0, w, h = self.region_px
        k = self.scale
        rows, cols = self.face.shape
        x = x0 + (np.arange(cols) + 0.5) / k
        y = y0 + h - (np.arange(rows) + 0.5) / k
        return np.stack(np.broadcast_arrays(x[None, :], y[:, None]), axis=-1)


class GpuMesh:
    """A mesh uploaded for flat shading: one vertex per face corner with its face's normal and index.

    Create with :meth:`Renderer.upload`; :meth:`release` frees the GPU buffers.

    Positions are uploaded relative to the centre of the mesh's bounding box and divided by its
    half-extent (computed in float64), and :attr:`model` maps them back; the renderer folds it into
    the model-view-projection in float64.  float32 positions and matrices would otherwise lose the
    shape of a model far from the origin (at 1e4-1e5 model units, all of it) or at an extreme scale:
    pictures are invariant under translation and scaling of the model, as the JND profile is.

    Attributes
    ----------
    model : (4, 4) float64
        Uploaded coordinates -> model coordinates (a uniform scale and a translation).
    """

    def __init__(self, renderer: "Renderer", vertices, faces, values=None) -> None:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError("mesh: expected (n, 3) vertices and (m, 3) triangle faces")
        if f.shape[0] == 0:
            raise ValueError("mesh: has no faces to draw")
        if f.shape[0] >= MAX_FACES:
            raise ValueError(f"mesh: {f.shape[0]} faces; the face-id pass supports fewer than {MAX_FACES}")
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise ValueError(f"mesh: face indices must be in [0, {v.shape[0] - 1}]")
        m = f.shape[0]
        used = v[f.ravel()]
        lo, hi = used.min(axis=0), used.max(axis=0)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("mesh: vertices used by faces must have finite coordinates")
        centre = (lo + hi) / 2.0
        half = float(np.max(hi - lo)) / 2.0
        scale = half if half > 0 and np.isfinite(half) else 1.0
        self.model = np.diag([scale, scale, scale, 1.0])
        self.model[:3, 3] = centre
        data = np.empty((m, 3, 8), dtype=np.float32)
        data[:, :, 0:3] = (v[f] - centre) / scale
        data[:, :, 3:6] = face_normals(v, f)[:, None, :]
        data[:, :, 6] = np.arange(m, dtype=np.float64)[:, None]
        if values is None:
            data[:, :, 7] = 0.0
        else:
            vals = np.asarray(values, dtype=np.float64)
            if vals.shape != (v.shape[0],):
                raise ValueError(f"values: expected one value per vertex ({v.shape[0]}), got shape {vals.shape}")
            data[:, :, 7] = vals[f]
        ctx = renderer.ctx
        self.ctx = ctx
        self.n_faces = m
        self.has_values = values is not None
        self.vbo = ctx.buffer(data.tobytes())
        content = [(self.vbo, "3f 3f 1f 1f", "in_position", "in_normal", "in_face", "in_value")]
        self.vao_shade = ctx.vertex_array(renderer._prog_shade, content, skip_errors=True)
        self.vao_id = ctx.vertex_array(renderer._prog_id, content, skip_errors=True)

    @_in_context
    def release(self) -> None:
        for obj in (self.vao_shade, self.vao_id, self.vbo):
            obj.release()


@dataclass(frozen=True, eq=False)
class _Item:
    gpu: GpuMesh
    viewport: tuple[int, int, int, int]
    mvp: np.ndarray  # (4, 4) float64: view-projection times the mesh's GpuMesh.model
    light: np.ndarray  # (3,)
    slot: int
    value_range: tuple[float, float] | None


class Renderer:
    """Draws flat-shaded meshes into a frame and reads it back.

    Parameters
    ----------
    target : moderngl.Context or stimuli.window.Window
        A context (offscreen rendering into textures; ``moderngl.create_standalone_context(backend="egl")``
        works headless) or a window (the encode pass draws into its back buffer; call
        ``window.swap()`` to show it).  :meth:`offscreen` creates its own EGL context.
    size_px : (int, int), optional
        Frame width and height.  Required for a context; for a window, its framebuffer size.
    samples : int
        Multisampling of the scene pass: 0 (none) or 2, 4, ... up to ``ctx.max_samples``.
    transfer : GammaTransfer or Calibration, optional
        Linear-to-display transfer.  Default ``GammaTransfer(2.2)``.
    dither : bool
        Ordered dithering before quantisation (sub-LSB mean luminance, :mod:`stimuli.transfer`).
    output_bits : {8, 10, None}
        Offscreen output: 8-bit, 10-bit, or ``None`` for unquantised float (tests).  For a window it
        is the window's bits per channel (8 unless it got a 10-bit framebuffer) and must be left at
        its default or match.
    background : float
        Linear luminance of pixels no mesh covers, in [0, 1].
    ambient : float
        Ambient term, in [0, 1): ``L = ambient + (1 - ambient) * max(l . n, 0)``.
    cull_back_faces : bool
        Skip faces wound clockwise on screen (closed meshes render the same, a little faster).
    """

    def __init__(
        self,
        target,
        size_px: tuple[int, int] | None = None,
        *,
        samples: int = 0,
        transfer: GammaTransfer | Calibration | None = None,
        dither: bool = True,
        output_bits: int | None = 8,
        background: float = 0.0,
        ambient: float = 0.0,
        cull_back_faces: bool = False,
    ) -> None:
        self._owned_ctx = None
        self._window = None
        if isinstance(target, moderngl.Context):
            ctx = target
            if size_px is None:
                raise ValueError("size_px: required when rendering offscreen into a context")
            size = _size(size_px, "size_px")
            if output_bits not in (8, 10, None):
                raise ValueError(f"output_bits={output_bits!r}: expected 8, 10 or None (float output)")
        elif hasattr(target, "ctx") and hasattr(target, "framebuffer_size_px"):
            self._window = target
            ctx = target.ctx
            size = _size(target.framebuffer_size_px, "window.framebuffer_size_px")
            if size_px is not None and _size(size_px, "size_px") != size:
                raise ValueError(f"size_px={size_px!r}: must match the window's framebuffer size {size}")
            window_bits = 10 if target.bits_per_channel >= 10 else 8
            if output_bits not in (8, window_bits):
                raise ValueError(f"output_bits={output_bits!r}: the window has {target.bits_per_channel} bits per channel")
            output_bits = window_bits
        else:
            raise ValueError(f"target={target!r}: expected a moderngl.Context or a stimuli.window.Window")
        if int(samples) != samples or samples < 0 or (samples and samples & (samples - 1)):
            raise ValueError(f"samples={samples!r}: must be 0 (no multisampling) or a power of two")
        if samples > ctx.max_samples:
            raise ValueError(f"samples={samples!r}: this GL offers at most {ctx.max_samples}")
        transfer = GammaTransfer() if transfer is None else transfer
        if not isinstance(transfer, (GammaTransfer, Calibration)):
            raise ValueError(f"transfer={transfer!r}: expected a GammaTransfer or a Calibration")
        if isinstance(transfer, Calibration) and output_bits is not None and transfer.bits != output_bits:
            raise ValueError(f"transfer: the calibration was measured at {transfer.bits} bits per channel, "
                             f"the output has {output_bits}")
        self.ctx = ctx
        self.size_px = size
        self.samples = 0 if samples == 1 else int(samples)
        self.transfer = transfer
        self.dither = bool(dither)
        self.output_bits = output_bits
        self.background = _level(background, "background")
        self.ambient = _level(ambient, "ambient", upper_open=True)
        self.cull_back_faces = bool(cull_back_faces)
        self._items: list[_Item] | None = None
        self._transient: list[GpuMesh] = []
        self._cache: OrderedDict[int, tuple[weakref.ref, GpuMesh]] = OrderedDict()
        self._id_fbos: dict[tuple[int, int], tuple] = {}
        _make_current(ctx)
        self._build()

    # ------------------------------------------------------------------ construction

    @classmethod
    def offscreen(cls, size_px: tuple[int, int], **options) -> "Renderer":
        """A renderer with its own headless EGL context (released with :meth:`release`)."""
        ctx = moderngl.create_standalone_context(backend="egl")
        try:
            renderer = cls(ctx, size_px, **options)
        except Exception:
            ctx.release()
            raise
        renderer._owned_ctx = ctx
        return renderer

    def _build(self) -> None:
        ctx = self.ctx
        w, h = self.size_px
        scene_vert = _shader("scene.vert.glsl")
        self._prog_shade = ctx.program(vertex_shader=scene_vert, fragment_shader=_shader("shade.frag.glsl"))
        self._prog_id = ctx.program(vertex_shader=scene_vert, fragment_shader=_shader("face_id.frag.glsl"))
        self._prog_encode = {grey: self._encode_program(grey) for grey in (True, False)}
        self._vao_encode = {grey: ctx.vertex_array(prog, []) for grey, prog in self._prog_encode.items()}

        self._linear = ctx.texture((w, h), 4, dtype="f4")
        self._linear.filter = (moderngl.NEAREST, moderngl.NEAREST)
        if self.samples:
            self._scene_colour = ctx.renderbuffer((w, h), 4, samples=self.samples, dtype="f4")
            self._scene_depth = ctx.depth_renderbuffer((w, h), samples=self.samples)
            self._scene_fbo = ctx.framebuffer([self._scene_colour], self._scene_depth)
            self._resolve_fbo = ctx.framebuffer([self._linear])
        else:
            self._scene_colour = None
            self._scene_depth = ctx.depth_renderbuffer((w, h))
            self._scene_fbo = ctx.framebuffer([self._linear], self._scene_depth)
            self._resolve_fbo = None

        if self._window is not None:
            self._output_tex = None
            self._output_fbo = ctx.screen
        else:
            dtype = {8: "f1", 10: "nu2", None: "f4"}[self.output_bits]
            self._output_tex = ctx.texture((w, h), 4, dtype=dtype)
            self._output_fbo = ctx.framebuffer([self._output_tex])

        self._dither_tex = ctx.texture((8, 8), 1, bayer_thresholds(8).astype("f4").tobytes(), dtype="f4")
        self._dither_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        table_bits = self.output_bits if self.output_bits is not None else (
            self.transfer.bits if isinstance(self.transfer, Calibration) else 10)
        table = self.transfer.luminance_table(table_bits).astype("f4")
        self._table_tex = ctx.texture((table.size, 1), 1, table.tobytes(), dtype="f4")
        self._table_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        index = _code_index(table)
        self._index_tex = ctx.texture((index.size, 1), 1, index.tobytes(), dtype="f4")
        self._index_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._colormap_tex = None
        self._colormap_key = None

        for enc in self._prog_encode.values():
            for name, value in (("u_linear", 0), ("u_dither", 1), ("u_table", 2), ("u_index", 4),
                                ("u_max_code", 0 if self.output_bits is None else max_code(self.output_bits)),
                                ("u_gamma", self.transfer.gamma if isinstance(self.transfer, GammaTransfer) else 1.0)):
                if name in enc:  # the compiler drops uniforms a configuration does not use
                    enc[name].value = value
        self._prog_shade["u_ambient"].value = self.ambient
        if "u_colormap" in self._prog_shade:
            self._prog_shade["u_colormap"].value = 3

    def _encode_program(self, grey: bool):
        defines = []
        if isinstance(self.transfer, GammaTransfer):
            defines.append("TRANSFER_GAMMA")
        if self.dither:
            defines.append("DITHER")
        if self.output_bits is None:
            defines.append("FLOAT_OUTPUT")
        if grey:
            defines.append("GREY")
        version, body = _shader("encode.frag.glsl").split("\n", 1)
        source = "\n".join([version] + [f"#define {d}" for d in defines] + [body])
        return self.ctx.program(vertex_shader=_shader("fullscreen.vert.glsl"), fragment_shader=source)

    # ------------------------------------------------------------------ meshes

    @_in_context
    def upload(self, mesh, *, values=None) -> GpuMesh:
        """Upload a mesh (anything with ``vertices`` (n, 3) and ``faces`` (m, 3)) for drawing.

        The caller owns the result (``release()`` it); :meth:`draw` and :meth:`draw_pair` also
        accept meshes directly and cache them.
        """
        return GpuMesh(self, mesh.vertices, mesh.faces, values)

    def _gpu(self, mesh, values=None) -> GpuMesh:
        if isinstance(mesh, GpuMesh):
            if values is not None:
                raise ValueError("values: pass them to upload() for an already uploaded mesh")
            return mesh
        if not hasattr(mesh, "vertices") or not hasattr(mesh, "faces"):
            raise ValueError(f"mesh={mesh!r}: expected a mesh with vertices and faces, or a GpuMesh")
        if values is not None or not isinstance(mesh, Mesh):
            # Mutable meshes and per-vertex values are uploaded every time: their contents may change.
            gpu = GpuMesh(self, mesh.vertices, mesh.faces, values)
            self._transient.append(gpu)
            return gpu
        for dead in [k for k, (ref, _) in self._cache.items() if ref() is None]:
            self._cache.pop(dead)[1].release()  # the mesh is gone: free its buffers now
        key = id(mesh)
        hit = self._cache.get(key)
        if hit is not None and hit[0]() is mesh:
            self._cache.move_to_end(key)
            return hit[1]
        if hit is not None:
            hit[1].release()
            del self._cache[key]
        gpu = GpuMesh(self, mesh.vertices, mesh.faces)
        self._cache[key] = (weakref.ref(mesh), gpu)
        while len(self._cache) > MESH_CACHE_SIZE:
            _, (_, old) = self._cache.popitem(last=False)
            old.release()
        return gpu

    # ------------------------------------------------------------------ drawing

    @_in_context
    def draw(self, mesh, camera: Camera, light, *, values=None, value_range=None, colormap=None) -> None:
        """Draw one mesh over the whole frame.

        Parameters
        ----------
        mesh : jnd.mesh.Mesh, mesh-like or GpuMesh
        camera : jnd.display.Camera
            Its ``viewport_px`` must be the frame size.
        light : str or (3,) float
            ``front``, ``top-left`` (fixed to the camera) or a model-space direction towards the light.
        values : (n,) float, optional
            Per-vertex values to colour the mesh with (interpolated across faces), times the shading.
        value_range : (float, float), optional
            Values mapped to the two ends of the colour map; default their min and max over the faces.
        colormap : (k, 3) float in [0, 1], optional
            Display-encoded RGB colours (e.g. a matplotlib colour map sampled at k points); required
            with ``values``.
        """
        self._check_camera(camera, self.size_px, "draw")
        w, h = self.size_px
        self._begin()
        vr = None
        if values is not None:
            vr = self._prepare_values(mesh, values, value_range, colormap)
        gpu = self._gpu(mesh, values)
        items = [_Item(gpu, (0, 0, w, h), camera.view_projection() @ gpu.model, resolve_light(light, camera), 0, vr)]
        self._render(items)

    @_in_context
    def draw_pair(self, reference, test, camera: Camera, light) -> None:
        """Draw ``reference`` in the left half and ``test`` in the right half, with one camera and light.

        Parameters
        ----------
        reference, test : jnd.mesh.Mesh, mesh-like or GpuMesh
        camera : jnd.display.Camera
            Its ``viewport_px`` must be half the frame: ``(W // 2, H)``.
        light : str or (3,) float
            As in :meth:`draw`; a camera-relative name is resolved once for both.
        """
        w, h = self.size_px
        if w % 2:
            raise ValueError(f"size_px={self.size_px!r}: the width must be even to draw a pair side by side")
        self._check_camera(camera, (w // 2, h), "draw_pair")
        l_model = resolve_light(light, camera)
        mvp = camera.view_projection()
        self._begin()
        ref_gpu, test_gpu = self._gpu(reference), self._gpu(test)
        items = [
            _Item(ref_gpu, (0, 0, w // 2, h), mvp @ ref_gpu.model, l_model, 0, None),
            _Item(test_gpu, (w // 2, 0, w // 2, h), mvp @ test_gpu.model, l_model, 1, None),
        ]
        self._render(items)

    @_in_context
    def draw_stimulus(self, stimulus) -> None:
        """Draw a :class:`~stimuli.csf.CSFStimulus` or :class:`~stimuli.masking.MaskingStimulus` (reference left)."""
        self.draw_pair(stimulus.reference, stimulus.test, stimulus.camera, stimulus.light)

    @_in_context
    def show_uniform(self, luminance: float) -> None:
        """Fill the frame with one linear luminance (through the transfer and dithering)."""
        lum = _level(luminance, "luminance")
        self._scene_fbo.use()
        self._scene_fbo.clear(lum, lum, lum, 1.0, depth=1.0)
        self._resolve()
        self._items = []
        self._encode()

    @_in_context
    def show_image(self, image, *, background: float | None = None) -> None:
        """Show a linear-luminance image centred on a uniform background (e.g. instructions drawn with Pillow).

        Parameters
        ----------
        image : (h, w) or (h, w, 3) float in [0, 1]
            Linear luminance (or linear RGB), row 0 at the top; at most the frame size.
        background : float, optional
            Linear luminance around the image; default the renderer's background.
        """
        img = np.asarray(image, dtype=np.float32)
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"image: expected an (h, w) or (h, w, 3) array, got shape {np.shape(image)}")
        w, h = self.size_px
        ih, iw = img.shape[:2]
        if ih > h or iw > w:
            raise ValueError(f"image: {iw}x{ih} pixels is larger than the frame {w}x{h}")
        if not np.all(np.isfinite(img)) or img.min() < 0 or img.max() > 1:
            raise ValueError("image: values must be finite linear luminance in [0, 1]")
        bg = self.background if background is None else _level(background, "background")
        frame = np.full((h, w, 4), bg, dtype=np.float32)
        frame[:, :, 3] = 1.0
        top, left = (h - ih) // 2, (w - iw) // 2
        frame[top:top + ih, left:left + iw, :3] = img
        self._linear.write(np.ascontiguousarray(frame[::-1]).tobytes())
        self._items = []
        self._encode(grey=bool(np.all(img == img[:, :, :1])))

    # ------------------------------------------------------------------ read-back

    def _region(self, region_px) -> tuple[int, int, int, int]:
        w, h = self.size_px
        if region_px is None:
            return (0, 0, w, h)
        try:
            x0, y0, rw, rh = (int(v) for v in region_px)
        except (TypeError, ValueError):
            raise ValueError(f"region_px={region_px!r}: expected four integers (x0, y0, width, height)") from None
        if rw <= 0 or rh <= 0 or x0 < 0 or y0 < 0 or x0 + rw > w or y0 + rh > h:
            raise ValueError(f"region_px={region_px!r}: must lie inside the {w}x{h} frame")
        return (x0, y0, rw, rh)

    @_in_context
    def read_linear(self, *, region_px: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Linear light of the last frame before encoding (resolved if multisampled), ``(H, W, 3)`` float32.

        ``region_px = (x0, y0, width, height)`` (window coordinates, y up) reads only that part.
        """
        x0, y0, rw, rh = self._region(region_px)
        fbo = self._resolve_fbo if self._resolve_fbo is not None else self._scene_fbo
        raw = fbo.read(viewport=(x0, y0, rw, rh), components=4, dtype="f4")
        a = np.frombuffer(raw, dtype=np.float32).reshape(rh, rw, 4)
        return np.ascontiguousarray(a[::-1, :, :3])

    @_in_context
    def read_luminance(self, *, region_px: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Linear luminance of the last frame before encoding, ``(H, W)`` float32 (the red channel)."""
        return np.ascontiguousarray(self.read_linear(region_px=region_px)[:, :, 0])

    @_in_context
    def read_encoded(self, *, region_px: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """The output as encoded values in [0, 1] (``code / N`` when quantised), ``(H, W, 3)`` float32.

        For a window this reads its back buffer: call it before ``window.swap()``.
        """
        x0, y0, rw, rh = self._region(region_px)
        raw = self._output_fbo.read(viewport=(x0, y0, rw, rh), components=3, dtype="f4")
        a = np.frombuffer(raw, dtype=np.float32).reshape(rh, rw, 3)
        return np.ascontiguousarray(a[::-1])

    @_in_context
    def read_codes(self, *, region_px: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Display codes of the output, ``(H, W, 3)`` uint16 (0..255 or 0..1023)."""
        if self.output_bits is None:
            raise ValueError("read_codes: the output is unquantised (output_bits=None); use read_encoded()")
        n = max_code(self.output_bits)
        return np.rint(self.read_encoded(region_px=region_px) * n).astype(np.uint16)

    @_in_context
    def read_image(self, *, region_px: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """The output as an 8-bit RGB image (``(H, W, 3)`` uint8), e.g. to save as PNG."""
        return np.clip(np.rint(self.read_encoded(region_px=region_px) * 255.0), 0, 255).astype(np.uint8)

    @_in_context
    def read_displayed_luminance(self, *, region_px: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Normalised luminance the display emits, through the transfer, ``(H, W)`` float64 (red channel)."""
        if self.output_bits is None:
            return self.transfer.decode(self.read_encoded(region_px=region_px)[:, :, 0])
        return self.transfer.luminance_table(self.output_bits)[self.read_codes(region_px=region_px)[:, :, 0]]

    @_in_context
    def read_face_ids(self, *, region_px: tuple[int, int, int, int] | None = None, scale: int = 1) -> FaceIds:
        """Render the face-id pass of the last :meth:`draw` / :meth:`draw_pair` and read it.

        Parameters
        ----------
        region_px : (x0, y0, width, height), optional
            Part of the frame to cover, window coordinates (y up); default the whole frame.
        scale : int
            Samples per pixel along each axis (>= 1): the region is rasterised at ``scale`` times
            the resolution (the projection is the same; a crop transform in front of it maps the
            region to the id buffer), to measure faces a few pixels wide.  At ``scale=1`` the
            pass uses the frame's own viewports, so it rasterises exactly the pixels the luminance
            pass did.

        Returns
        -------
        FaceIds
        """
        if self._items is None:
            raise ValueError("read_face_ids: nothing has been drawn yet")
        if int(scale) != scale or scale < 1:
            raise ValueError(f"scale={scale!r}: must be an integer >= 1")
        k = int(scale)
        x0, y0, rw, rh = self._region(region_px)
        # Scale 1: the frame's own viewports (the same rasterisation as the luminance pass), read
        # back in the region.  Scale > 1: the region alone, through a crop transform.
        native = k == 1
        fw, fh = (self.size_px if native else (rw * k, rh * k))
        limit = min(self.ctx.info["GL_MAX_TEXTURE_SIZE"], 16384)
        if fw > limit or fh > limit or fw * fh > MAX_ID_SAMPLES:
            raise ValueError(f"region_px={region_px!r}, scale={scale!r}: {fw}x{fh} samples is too many "
                             f"(at most {limit} per side and {MAX_ID_SAMPLES} in all)")
        fbo = self._id_fbo(fw, fh)
        ctx = self.ctx
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        self._set_cull()
        prog = self._prog_id
        try:
            for item in self._items:
                vx, vy, vw, vh = item.viewport
                if native:
                    ctx.viewport = item.viewport
                    ctx.scissor = None
                    mvp = item.mvp
                else:
                    crop = np.eye(4)
                    crop[0, 0], crop[0, 3] = vw / rw, (2.0 * (vx - x0) + vw) / rw - 1.0
                    crop[1, 1], crop[1, 3] = vh / rh, (2.0 * (vy - y0) + vh) / rh - 1.0
                    mvp = crop @ item.mvp
                    sx0, sy0 = max((vx - x0) * k, 0), max((vy - y0) * k, 0)
                    sx1, sy1 = min((vx + vw - x0) * k, fw), min((vy + vh - y0) * k, fh)
                    if sx1 <= sx0 or sy1 <= sy0:
                        continue
                    ctx.viewport = (0, 0, fw, fh)
                    ctx.scissor = (sx0, sy0, sx1 - sx0, sy1 - sy0)
                prog["u_mvp"].write(np.ascontiguousarray(mvp.T, dtype="f4").tobytes())
                prog["u_slot"].value = float(item.slot)
                item.gpu.vao_id.render(moderngl.TRIANGLES)
        finally:
            ctx.scissor = None
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        if native:
            raw = fbo.read(viewport=(x0, y0, rw, rh), components=4, dtype="f4")
        else:
            raw = fbo.read(viewport=(0, 0, fw, fh), components=4, dtype="f4")
        a = np.frombuffer(raw, dtype=np.float32).reshape(rh * k, rw * k, 4)[::-1]
        face = np.rint(a[:, :, 0]).astype(np.int64) - 1
        slot = np.where(face >= 0, np.rint(a[:, :, 1]).astype(np.int64), -1)
        return FaceIds(face=face, slot=slot, region_px=(x0, y0, rw, rh), scale=k)

    @_in_context
    def finish(self) -> None:
        """Wait until the GPU has finished the frame (for timing)."""
        self.ctx.finish()

    # ------------------------------------------------------------------ internals

    def _check_camera(self, camera: Camera, viewport: tuple[int, int], what: str) -> None:
        if not isinstance(camera, Camera):
            raise ValueError(f"camera={camera!r}: expected a jnd.display.Camera")
        if tuple(camera.viewport_px) != tuple(viewport):
            raise ValueError(f"camera.viewport_px={camera.viewport_px!r}: must be {viewport} for {what} "
                             f"in a {self.size_px[0]}x{self.size_px[1]} frame")

    def _prepare_values(self, mesh, values, value_range, colormap) -> tuple[float, float]:
        vals = np.asarray(values, dtype=np.float64)
        faces = np.asarray(mesh.faces)
        if vals.ndim != 1 or vals.shape[0] != np.asarray(mesh.vertices).shape[0]:
            raise ValueError(f"values: expected one value per vertex ({np.asarray(mesh.vertices).shape[0]}), "
                             f"got shape {vals.shape}")
        referenced = np.zeros(vals.shape[0], dtype=bool)  # np.unique(faces) without numpy 2.4's slow hash table
        referenced[faces.ravel()] = True
        used = vals[referenced]
        if not np.all(np.isfinite(used)):
            raise ValueError(f"values: {int(np.sum(~np.isfinite(used)))} vertices used by faces have NaN or "
                             "infinite values")
        if value_range is None:
            lo, hi = float(used.min()), float(used.max())
        else:
            lo, hi = (float(x) for x in value_range)
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
            raise ValueError(f"value_range={value_range!r}: must be two finite numbers lo <= hi")
        if hi == lo:
            lo, hi = lo - 0.5, hi + 0.5
        if colormap is None:
            raise ValueError("colormap: required with values, e.g. a matplotlib colour map sampled to (256, 3)")
        cmap = np.asarray(colormap, dtype=np.float64)
        if cmap.ndim != 2 or cmap.shape[1] not in (3, 4) or cmap.shape[0] < 2:
            raise ValueError(f"colormap: expected a (k, 3) array of RGB colours, k >= 2, got shape {cmap.shape}")
        if not np.all(np.isfinite(cmap)) or cmap.min() < 0 or cmap.max() > 1:
            raise ValueError("colormap: colours must be in [0, 1]")
        rgb = self.transfer.decode(cmap[:, :3])  # display-encoded -> linear light
        rgba = np.concatenate([rgb, np.ones((rgb.shape[0], 1))], axis=1).astype("f4")
        key = rgba.tobytes()
        if key != self._colormap_key:
            if self._colormap_tex is not None:
                self._colormap_tex.release()
            self._colormap_tex = self.ctx.texture((rgba.shape[0], 1), 4, key, dtype="f4")
            self._colormap_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self._colormap_tex.repeat_x = False
            self._colormap_tex.repeat_y = False
            self._colormap_key = key
        return (lo, hi)

    def _begin(self) -> None:
        # Transient uploads live until the next frame (the face-id pass may redraw them).
        for gpu in self._transient:
            gpu.release()
        self._transient = []

    def _set_cull(self) -> None:
        if self.cull_back_faces:
            self.ctx.front_face = "ccw"
            self.ctx.cull_face = "back"
            self.ctx.enable(moderngl.CULL_FACE)
        else:
            self.ctx.disable(moderngl.CULL_FACE)

    def _render(self, items: list[_Item]) -> None:
        ctx = self.ctx
        bg = self.background
        self._scene_fbo.use()
        self._scene_fbo.clear(bg, bg, bg, 1.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        self._set_cull()
        prog = self._prog_shade
        try:
            for item in items:
                ctx.viewport = item.viewport
                prog["u_mvp"].write(np.ascontiguousarray(item.mvp.T, dtype="f4").tobytes())
                prog["u_light"].value = tuple(float(x) for x in item.light)
                colour = item.value_range is not None
                prog["u_colour"].value = colour
                if colour:
                    prog["u_value_range"].value = item.value_range
                    self._colormap_tex.use(3)
                item.gpu.vao_shade.render(moderngl.TRIANGLES)
        finally:
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self._resolve()
        self._items = items
        self._encode(grey=all(item.value_range is None for item in items))

    def _resolve(self) -> None:
        if self._resolve_fbo is not None:
            self.ctx.copy_framebuffer(self._resolve_fbo, self._scene_fbo)

    def _encode(self, grey: bool = True) -> None:
        ctx = self.ctx
        w, h = self.size_px
        self._output_fbo.use()
        ctx.viewport = (0, 0, w, h)
        self._linear.use(0)
        self._dither_tex.use(1)
        self._table_tex.use(2)
        self._index_tex.use(4)
        self._vao_encode[grey].render(moderngl.TRIANGLES, vertices=3)

    def _id_fbo(self, w: int, h: int):
        key = (w, h)
        if key not in self._id_fbos:
            while len(self._id_fbos) >= 3:  # a full frame and a couple of measurement regions
                for obj in self._id_fbos.pop(next(iter(self._id_fbos))):
                    obj.release()
            tex = self.ctx.texture((w, h), 4, dtype="f4")
            depth = self.ctx.depth_renderbuffer((w, h))
            fbo = self.ctx.framebuffer([tex], depth)
            self._id_fbos[key] = (fbo, tex, depth)
        return self._id_fbos[key][0]

    def release(self) -> None:
        """Free every GL object (and the context, if :meth:`offscreen` created it)."""
        self._release_objects()
        if self._owned_ctx is not None:
            self._owned_ctx.release()
            self._owned_ctx = None

    @_in_context
    def _release_objects(self) -> None:
        for _, gpu in self._cache.values():
            gpu.release()
        self._cache.clear()
        for gpu in self._transient:
            gpu.release()
        self._transient = []
        for objs in self._id_fbos.values():
            for obj in objs:
                obj.release()
        self._id_fbos.clear()
        for obj in (*self._vao_encode.values(), *self._prog_encode.values(), self._prog_shade, self._prog_id, self._scene_fbo,
                    self._resolve_fbo, self._scene_colour, self._scene_depth, self._linear, self._dither_tex,
                    self._table_tex, self._index_tex, self._colormap_tex, self._output_tex):
            if obj is not None:
                obj.release()
        if self._output_fbo is not None and self._window is None:
            self._output_fbo.release()
        self._items = None

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
