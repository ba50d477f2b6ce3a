"""A glfw window with a moderngl context, for real sessions (the only module that imports glfw).

Use it with the same :class:`stimuli.render.Renderer` as offscreen rendering::

    with Window(fullscreen=True) as window:
        renderer = Renderer(window)
        renderer.draw_stimulus(stimulus)
        shown_at_s = window.swap()
        while not (events := window.poll_events()):
            ...
        # events[0].key == "y", events[0].time_s - shown_at_s is the reaction time

glfw needs an X display (``DISPLAY``); on a headless machine run it under Xvfb.  ``glfw.init()`` only
warns when it fails; here every glfw warning during creation is collected and a failure raises a
``RuntimeError`` that quotes them.  Under Xvfb vsync is ignored and the monitor reports a refresh
rate of 0 (see :attr:`Window.refresh_rate_hz`), so nothing here relies on vsync.

Bits per channel: ``bits_per_channel=10`` asks glfw for a 10-bit framebuffer; whether the
platform gave one is :attr:`Window.bits_per_channel` (read from the context's default
framebuffer).  With 8 bits the renderer's dithering provides the sub-LSB steps.
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Literal

import glfw
import moderngl

KeyAction = Literal["press", "release", "repeat"]

_ACTIONS = {glfw.PRESS: "press", glfw.RELEASE: "release", glfw.REPEAT: "repeat"}
#: glfw key codes to names: ``KEY_Y`` -> ``"y"``, ``KEY_ESCAPE`` -> ``"escape"``, ``KEY_LEFT`` -> ``"left"``.
KEY_NAMES: Mapping[int, str] = MappingProxyType({
    getattr(glfw, name): name[4:].lower() for name in dir(glfw)
    if name.startswith("KEY_") and name not in ("KEY_LAST", "KEY_UNKNOWN") and isinstance(getattr(glfw, name), int)
})


@dataclass(frozen=True)
class KeyEvent:
    """A key press, release or auto-repeat.

    Attributes
    ----------
    key : str
        Lower-case glfw key name without ``KEY_``: ``"y"``, ``"n"``, ``"space"``, ``"escape"``,
        ``"left"``, ``"kp_1"``...; ``"unknown"`` for keys glfw does not name.
    action : {"press", "release", "repeat"}
    time_s : float, seconds
        ``glfw.get_time()`` when the event was processed (same clock as :meth:`Window.swap`).
    """

    key: str
    action: KeyAction
    time_s: float


@dataclass(frozen=True)
class MouseEvent:
    """A mouse button press or release, or a cursor move while a button is held (a drag).

    Attributes
    ----------
    action : {"press", "release", "move"}
    button : {"left", "right", "middle"} or None
        The button pressed or released; for a move, the first button held.
    x_px, y_px : float, screen coordinates (pixels from the window's top-left corner)
    time_s : float, seconds
        ``glfw.get_time()`` when the event was processed (the clock of :class:`KeyEvent`).
    """

    action: str
    button: str | None
    x_px: float
    y_px: float
    time_s: float


_BUTTONS = {0: "left", 1: "right", 2: "middle"}


class _GlfwWarnings:
    """Collect glfw warnings during a block, so that a failure can quote them."""

    def __enter__(self):
        self._ctx = warnings.catch_warnings(record=True)
        self.records = self._ctx.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc):
        self._ctx.__exit__(*exc)

    def messages(self) -> str:
        return "; ".join(str(r.message) for r in self.records) or "no message from glfw"


class Window:
    """A glfw window with an OpenGL 3.3 core context wrapped by moderngl.

    Parameters
    ----------
    size_px : (int, int), optional
        Window size; default the monitor's resolution (always the monitor's in fullscreen).
    title : str
    fullscreen : bool
        Full screen on ``monitor`` at its current video mode.
    monitor : int
        Index into ``glfw.get_monitors()`` (0: primary) for fullscreen.
    visible : bool
        Show the window (a hidden window still renders, e.g. for tests).
    bits_per_channel : {8, 10}
        Colour depth to ask for; see :attr:`bits_per_channel` for what was granted.
    vsync : bool
        ``swap_interval(1)``; ignored by some platforms (Xvfb).
    hide_cursor : bool, optional
        Default: hidden in fullscreen.

    Only one window can exist at a time (glfw is initialised and terminated with it).
    """

    _open = False

    def __init__(
        self,
        size_px: tuple[int, int] | None = None,
        *,
        title: str = "jndlab",
        fullscreen: bool = False,
        monitor: int = 0,
        visible: bool = True,
        bits_per_channel: int = 8,
        vsync: bool = True,
        hide_cursor: bool | None = None,
    ) -> None:
        if bits_per_channel not in (8, 10):
            raise ValueError(f"bits_per_channel={bits_per_channel!r}: expected 8 or 10")
        if size_px is not None:
            w, h = size_px
            if int(w) != w or int(h) != h or w <= 0 or h <= 0:
                raise ValueError(f"size_px={size_px!r}: must be two positive integers (width, height)")
        if Window._open:
            raise RuntimeError("Window: only one window at a time (close the other one first)")
        self._handle = None
        self._key_callback: Callable[[KeyEvent], None] | None = None
        self._events: deque[KeyEvent] = deque()
        self._mouse: deque[MouseEvent] = deque()
        self._buttons_down: list[str] = []
        with _GlfwWarnings() as caught:
            if not glfw.init():
                raise RuntimeError(f"glfw.init() failed ({caught.messages()}); glfw needs an X display "
                                   "(is DISPLAY set? on a headless machine run under Xvfb)")
        try:
            with _GlfwWarnings() as caught:
                monitors = glfw.get_monitors() or []
                if fullscreen and not (0 <= monitor < len(monitors)):
                    raise ValueError(f"monitor={monitor!r}: {len(monitors)} monitor(s) connected")
                mon = monitors[monitor] if monitors and 0 <= monitor < len(monitors) else glfw.get_primary_monitor()
                mode = glfw.get_video_mode(mon) if mon else None
                if fullscreen or size_px is None:
                    if mode is None:
                        raise RuntimeError(f"glfw reports no monitor video mode ({caught.messages()})")
                    width, height = mode.size.width, mode.size.height
                    self.refresh_rate_hz = float(mode.refresh_rate or 0)
                else:
                    width, height = int(size_px[0]), int(size_px[1])
                    self.refresh_rate_hz = float(mode.refresh_rate or 0) if mode else 0.0
                if fullscreen and size_px is not None and (int(size_px[0]), int(size_px[1])) != (width, height):
                    raise ValueError(f"size_px={size_px!r}: fullscreen uses the monitor's mode {width}x{height}")
                glfw.default_window_hints()
                glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
                glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
                glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
                glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
                glfw.window_hint(glfw.DOUBLEBUFFER, True)
                glfw.window_hint(glfw.SRGB_CAPABLE, False)
                glfw.window_hint(glfw.SAMPLES, 0)  # the renderer multisamples its own scene pass
                for hint in (glfw.RED_BITS, glfw.GREEN_BITS, glfw.BLUE_BITS):
                    glfw.window_hint(hint, bits_per_channel)
                glfw.window_hint(glfw.ALPHA_BITS, 2 if bits_per_channel == 10 else 8)
                glfw.window_hint(glfw.VISIBLE, bool(visible))
                glfw.window_hint(glfw.RESIZABLE, False)
                if fullscreen:
                    glfw.window_hint(glfw.REFRESH_RATE, mode.refresh_rate)
                handle = glfw.create_window(width, height, title, mon if fullscreen else None, None)
                if not handle:
                    raise RuntimeError(f"glfw.create_window failed ({caught.messages()})")
                self._handle = handle
                glfw.make_context_current(handle)
                glfw.swap_interval(1 if vsync else 0)
                if hide_cursor if hide_cursor is not None else fullscreen:
                    glfw.set_input_mode(handle, glfw.CURSOR, glfw.CURSOR_HIDDEN)
                glfw.set_key_callback(handle, self._on_key)
                glfw.set_mouse_button_callback(handle, self._on_mouse_button)
                glfw.set_cursor_pos_callback(handle, self._on_cursor)
            self.ctx = moderngl.create_context(require=330)
        except BaseException:
            self._terminate()
            raise
        Window._open = True
        self.fullscreen = bool(fullscreen)
        self.requested_bits_per_channel = int(bits_per_channel)

    # ------------------------------------------------------------------ properties

    @property
    def framebuffer_size_px(self) -> tuple[int, int]:
        """Drawable size in pixels (may differ from the window size on high-DPI screens)."""
        w, h = glfw.get_framebuffer_size(self._handle)
        return int(w), int(h)

    @property
    def bits_per_channel(self) -> int:
        """Red bits of the default framebuffer the platform actually gave."""
        return int(self.ctx.screen.bits["red"])

    @property
    def should_close(self) -> bool:
        """True once the user closed the window (or :meth:`request_close` was called)."""
        return self._handle is None or bool(glfw.window_should_close(self._handle))

    def request_close(self) -> None:
        glfw.set_window_should_close(self._handle, True)

    # ------------------------------------------------------------------ events and frames

    def _on_key(self, handle, key, scancode, action, mods) -> None:
        event = KeyEvent(key=KEY_NAMES.get(key, "unknown"), action=_ACTIONS.get(action, "press"), time_s=glfw.get_time())
        if self._key_callback is not None:
            self._key_callback(event)
        else:
            self._events.append(event)

    def _on_mouse_button(self, handle, button, action, mods) -> None:
        name = _BUTTONS.get(button)
        if name is None:
            return
        x, y = glfw.get_cursor_pos(handle)
        kind = "press" if action == glfw.PRESS else "release"
        if kind == "press":
            self._buttons_down.append(name)
        elif name in self._buttons_down:
            self._buttons_down.remove(name)
        self._mouse.append(MouseEvent(kind, name, float(x), float(y), glfw.get_time()))

    def _on_cursor(self, handle, x, y) -> None:
        if self._buttons_down:  # only drags are recorded: a resting hand must not flood the queue
            self._mouse.append(MouseEvent("move", self._buttons_down[0], float(x), float(y), glfw.get_time()))

    def mouse_events(self) -> list[MouseEvent]:
        """Return (and forget) the mouse events queued by the last :meth:`poll_events`/:meth:`wait_events`."""
        events = list(self._mouse)
        self._mouse.clear()
        return events

    def set_key_callback(self, callback: Callable[[KeyEvent], None] | None) -> None:
        """Call ``callback(event)`` for every key event instead of queueing it for :meth:`poll_events`."""
        self._key_callback = callback

    def poll_events(self) -> list[KeyEvent]:
        """Process pending window events; return (and forget) the queued key events, oldest first."""
        glfw.poll_events()
        events = list(self._events)
        self._events.clear()
        return events

    def wait_events(self, timeout_s: float) -> list[KeyEvent]:
        """Like :meth:`poll_events` but sleeps until an event arrives or ``timeout_s`` seconds pass."""
        if not timeout_s >= 0:
            raise ValueError(f"timeout_s={timeout_s!r}: must be >= 0 seconds")
        glfw.wait_events_timeout(timeout_s)
        events = list(self._events)
        self._events.clear()
        return events

    def swap(self) -> float:
        """Show the frame drawn into the back buffer; returns ``glfw.get_time()`` just after, seconds."""
        glfw.swap_buffers(self._handle)
        return float(glfw.get_time())

    @staticmethod
    def time_s() -> float:
        """The glfw clock, seconds (the clock of :class:`KeyEvent` and :meth:`swap`)."""
        return float(glfw.get_time())

    # ------------------------------------------------------------------ closing

    def _terminate(self) -> None:
        if self._handle is not None:
            glfw.destroy_window(self._handle)
            self._handle = None
        glfw.terminate()

    def close(self) -> None:
        """Destroy the window and terminate glfw (idempotent)."""
        if not Window._open or getattr(self, "ctx", None) is None:
            return
        self.ctx.release()
        self.ctx = None
        self._terminate()
        Window._open = False

    def __enter__(self) -> "Window":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
