"""The live 3D attitude views: one viser server per dataset, bound to 127.0.0.1 only.

Each :class:`AttitudeView` owns a ``viser.ViserServer`` (its own thread and event loop, on a free
loopback port read back with ``get_port()``), the scene of :mod:`imulab.viz.scene`, the playback
GUI (play / pause, speed, time slider, layout), the error readout, and a playback thread. The
time cursor is per dataset: every browser tab showing a dataset sees the same cursor, which is
also the one the dashboard's plots show (``set_cursor`` from the HTTP API, and the listeners of
:meth:`AttitudeView.subscribe` for the other direction).

Nothing here touches the FastAPI event loop: viser runs in its own thread, playback in another,
and listeners are called from those threads (they must hand over thread-safely, as
:class:`CursorFeed` does with ``loop.call_soon_threadsafe``).

:class:`ViserHub` creates the views lazily, keeps at most ``max_views`` of them (least recently
used evicted and stopped) and stops them all on shutdown.
"""

from __future__ import annotations

import asyncio
import hmac
import math
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np
import viser

from imulab.errors import InputError
from imulab.viz import scene as sc

AttitudeSource = Callable[[str], Mapping[str, tuple[np.ndarray, np.ndarray]]]
"""``get_attitude(dataset_id) -> {name: (t (n,) s, q (n, 4) wxyz sensor->ENU)}``; raises
LookupError (or InputError) for an unknown dataset."""

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")
LAYOUTS = ("side by side", "overlaid")
FRAME_PERIOD = 1.0 / 30.0  # s between playback frames (wall clock)
LOOPBACK = "127.0.0.1"
VIEW_SECRET_HEADER = "X-Imulab-View"
"""The header the relay sends with each view's secret; a websocket to a viser server without it
(any local process, or a web page scanning loopback ports) is closed before any scene data."""


@dataclass(frozen=True)
class CursorEvent:
    """A cursor change: ``t`` in seconds of the log, who moved it, and the playback state."""

    t: float
    source: str  # "viser" (slider or playback in the 3D view) or "api" (the dashboard's plots)
    playing: bool
    speed: float

    def as_dict(self) -> dict[str, object]:
        return {"t": self.t, "source": self.source, "playing": self.playing, "speed": self.speed}


Listener = Callable[[CursorEvent], None]


class AttitudeView:
    """The 3D attitude view of one dataset (see the module docstring).

    Parameters
    ----------
    dataset_id:
        The dataset shown (for the panel label).
    tracks:
        Up to three tracks (:func:`imulab.viz.scene.make_tracks`).
    """

    def __init__(self, dataset_id: str, tracks: list[sc.AttitudeTrack]) -> None:
        self.dataset_id = dataset_id
        self.tracks = tracks
        self.t_min = min(tr.t_min for tr in tracks)
        self.t_max = max(tr.t_max for tr in tracks)
        self._lock = threading.RLock()
        self._t = self.t_min
        self._speed = 1.0
        self._playing = threading.Event()
        self._stopped = threading.Event()
        self._listeners: list[Listener] = []
        self.server = viser.ViserServer(host=LOOPBACK, port=0, label=None, verbose=False)
        self.secret = secrets.token_urlsafe(32)
        _require_secret(self.server, self.secret)
        # The share button and its handler reach an outside service: hide it and make the
        # handler (looked up on the instance at call time) a no-op.
        self.server.request_share_url = sc._no_share_url  # type: ignore[method-assign]
        self.server.gui.configure_theme(
            show_share_button=False, show_logo=False, brand_color=sc.PANEL_BRAND_RGB
        )
        sc.set_initial_camera(self.server)
        sc.build_world(self.server.scene)
        self.bodies = sc.add_bodies(self.server.scene, tracks)
        self._build_gui()
        self._apply(self._t)
        self._thread = threading.Thread(
            target=self._playback_loop, name=f"imulab-viser-playback-{dataset_id}", daemon=True
        )
        self._thread.start()

    # -- public API ---------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The loopback port the viser server listens on."""
        return self.server.get_port()

    def state(self) -> CursorEvent:
        with self._lock:
            return CursorEvent(self._t, "state", self._playing.is_set(), self._speed)

    def set_cursor(
        self,
        t: float,
        source: str = "api",
        playing: bool | None = None,
        speed: float | None = None,
    ) -> CursorEvent:
        """Move the cursor to ``t`` seconds (clamped to the log), optionally play/pause/set speed.

        Updates the bodies, the slider and the readout, and notifies the listeners.
        """
        if not math.isfinite(t):
            raise InputError(f"cursor t must be a finite number of seconds, got {t}")
        if speed is not None and not (math.isfinite(speed) and 0.0 < speed <= 64.0):
            raise InputError(f"playback speed must be in (0, 64], got {speed}")
        with self._lock:
            if speed is not None:
                self._set_speed(speed)
            t = min(max(t, self.t_min), self.t_max)
            self._apply(t)
            if playing is not None:
                self._set_playing(playing)
            event = CursorEvent(self._t, source, self._playing.is_set(), self._speed)
        self._notify(event)
        return event

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(event)`` (from a viser or playback thread) on every cursor change.

        Returns the function that unsubscribes it.
        """
        with self._lock:
            self._listeners.append(listener)

        def unsubscribe() -> None:
            with self._lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return unsubscribe

    def close(self) -> None:
        """Stop the playback thread and the viser server (its clients are disconnected)."""
        self._stopped.set()
        self._playing.set()  # wake the playback thread so it sees the stop
        self._thread.join(timeout=2.0)
        self.server.stop()

    # -- GUI ----------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_html(sc.PANEL_STYLE_HTML)
        gui.add_html(sc.legend_html(self.tracks))
        step = _slider_step(self.t_max - self.t_min)
        self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
        self.speed_dropdown = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
        self.time_slider = gui.add_slider(
            "Time (s)", min=self.t_min, max=self.t_max, step=step, initial_value=self.t_min
        )
        self.layout_dropdown = gui.add_dropdown("Layout", LAYOUTS, initial_value=LAYOUTS[0])
        self.readout = gui.add_markdown(sc.error_readout_md(self.tracks, self.t_min))
        with gui.add_folder("Conventions (ENU, wxyz, body to earth)", expand_by_default=False):
            gui.add_markdown(sc.CONVENTIONS_MD)

        @self.play_button.on_click
        def _(event: viser.GuiEvent) -> None:
            with self._lock:
                playing = not self._playing.is_set()
                if playing and self._t >= self.t_max:
                    self._apply(self.t_min)
                self._set_playing(playing)
                ev = CursorEvent(self._t, "viser", playing, self._speed)
            self._notify(ev)

        @self.speed_dropdown.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:  # set from Python: already handled
                return
            with self._lock:
                self._speed = float(self.speed_dropdown.value.rstrip("x"))

        @self.time_slider.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:  # our own update (playback or the API): no echo
                return
            self.set_cursor(float(self.time_slider.value), source="viser")

        @self.layout_dropdown.on_update
        def _(event: viser.GuiEvent) -> None:
            self._set_layout(str(self.layout_dropdown.value))

    def _set_playing(self, playing: bool) -> None:
        if playing:
            self._playing.set()
        else:
            self._playing.clear()
        self.play_button.label = "Pause" if playing else "Play"
        self.play_button.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def _set_speed(self, speed: float) -> None:
        self._speed = speed
        label = f"{speed:g}x"
        if label in SPEEDS:
            self.speed_dropdown.value = label  # type: ignore[misc]

    def _set_layout(self, layout: str) -> None:
        key = "overlaid" if layout == "overlaid" else "side-by-side"
        positions = sc.body_positions(len(self.tracks), key)
        with self.server.atomic():
            for tr, pos in zip(self.tracks, positions, strict=True):
                body = self.bodies[tr.name]
                body.anchor.position = pos
                body.label.visible = key != "overlaid"
                body.board.opacity = 0.55 if key == "overlaid" else None

    # -- cursor and playback ------------------------------------------------------------------

    def _apply(self, t: float) -> None:
        """Show time ``t``: every body's orientation, the slider and the readout (lock held)."""
        self._t = t
        with self.server.atomic():
            for tr in self.tracks:
                q = sc.quaternion_at(tr, t)
                body = self.bodies[tr.name]
                valid = bool(np.all(np.isfinite(q)))
                if valid:
                    body.attitude.wxyz = q
                body.attitude.visible = valid
            self.time_slider.value = t  # type: ignore[misc]
            self.readout.content = sc.error_readout_md(self.tracks, t)

    def _notify(self, event: CursorEvent) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for listener in listeners:
            listener(event)

    def _playback_loop(self) -> None:
        last = time.monotonic()
        while not self._stopped.is_set():
            if not self._playing.is_set():
                self._playing.wait()
                last = time.monotonic()
                continue
            time.sleep(FRAME_PERIOD)
            now = time.monotonic()
            with self._lock:
                if self._stopped.is_set() or not self._playing.is_set():
                    continue
                t = min(self._t + (now - last) * self._speed, self.t_max)
                self._apply(t)
                if t >= self.t_max:
                    self._set_playing(False)
                event = CursorEvent(t, "viser", self._playing.is_set(), self._speed)
            last = now
            self._notify(event)


def _require_secret(server: viser.ViserServer, secret: str) -> None:
    """Make ``server`` close every websocket whose handshake lacks ``secret`` in the
    ``VIEW_SECRET_HEADER`` header, before it is sent anything.

    viser's websocket server accepts any connection; its connect callbacks run after the
    handshake and before the scene is streamed (viser.infra.WebsockServer), so the first one
    closes a connection without the secret. Connections made before the gate was installed
    (the port was open a few milliseconds earlier) cannot be the relay's: they are closed too.
    """
    ws = server._websock_server
    live = ws._live_connections
    expected = secret.encode()

    async def gate(client: viser.infra.WebsockClientConnection) -> None:
        conn = live.get(client.client_id)
        if conn is None:
            return
        request = conn.request
        given = request.headers.get(VIEW_SECRET_HEADER, "") if request is not None else ""
        if not hmac.compare_digest(given.encode("utf-8", "surrogatepass"), expected):
            await conn.close(code=1008, reason="connect through the dashboard")

    ws._client_connect_cb.insert(0, gate)
    loop = ws._background_event_loop
    if loop is not None:
        for conn in list(live.values()):
            asyncio.run_coroutine_threadsafe(conn.close(code=1008), loop)


def _slider_step(span: float) -> float:
    """A round slider step giving at least ~1,000 positions over ``span`` seconds."""
    if span <= 0:
        return 0.001
    raw = span / 1000.0
    exponent = math.floor(math.log10(raw))
    return float(10.0**exponent)


class CursorFeed:
    """Hands cursor events from viser's threads to one asyncio consumer (an SSE stream).

    Keeps only the latest event: a slow consumer skips intermediate positions rather than
    falling behind the playback.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._latest: CursorEvent | None = None
        self._ready = asyncio.Event()

    def push(self, event: CursorEvent) -> None:
        """Thread-safe: called from any thread."""
        try:
            self._loop.call_soon_threadsafe(self._set, event)
        except RuntimeError:  # the loop is closed: the consumer is gone
            pass

    def _set(self, event: CursorEvent) -> None:
        self._latest = event
        self._ready.set()

    async def next(self, timeout: float) -> CursorEvent | None:
        """The latest event not yet taken, or None after ``timeout`` seconds without one."""
        try:
            await asyncio.wait_for(self._ready.wait(), timeout)
        except asyncio.TimeoutError:
            return None
        self._ready.clear()
        event, self._latest = self._latest, None
        return event


class ViserHub:
    """The live views, created on first use from ``get_attitude`` and evicted LRU.

    Parameters
    ----------
    get_attitude:
        ``get_attitude(dataset_id) -> {name: (t, q)}`` (see :data:`AttitudeSource`).
    max_views:
        How many datasets keep a running viser server (each is a thread and a loopback port).
    """

    def __init__(self, get_attitude: AttitudeSource, max_views: int = 4) -> None:
        if max_views < 1:
            raise InputError(f"max_views must be >= 1, got {max_views}")
        self._get_attitude = get_attitude
        self._max_views = max_views
        self._lock = threading.Lock()
        self._views: OrderedDict[str, Future[AttitudeView]] = OrderedDict()

    def tracks(self, dataset_id: str) -> list[sc.AttitudeTrack]:
        """The checked tracks of a dataset, computed fresh (blocking: call from a thread)."""
        return sc.make_tracks(self._get_attitude(dataset_id))

    def view(self, dataset_id: str, tracks: list[sc.AttitudeTrack] | None = None) -> AttitudeView:
        """The running view of ``dataset_id``, created if needed (blocking: call from a thread).

        ``tracks`` (from :meth:`tracks`) are used when a view is created, instead of calling
        ``get_attitude`` again. Raises whatever ``get_attitude`` raises (LookupError for an
        unknown dataset) and InputError for unusable tracks; a failed creation is not cached.
        """
        evicted: list[Future[AttitudeView]] = []
        with self._lock:
            future = self._views.get(dataset_id)
            owner = future is None
            if future is None:
                future = Future()
                self._views[dataset_id] = future
                while len(self._views) > self._max_views:
                    _, old = self._views.popitem(last=False)
                    evicted.append(old)
            self._views.move_to_end(dataset_id)
        for old in evicted:
            _close_future(old)
        if owner:
            try:
                view = AttitudeView(
                    dataset_id, tracks if tracks is not None else self.tracks(dataset_id)
                )
            except BaseException as exc:
                with self._lock:
                    if self._views.get(dataset_id) is future:
                        del self._views[dataset_id]
                future.set_exception(exc)
                raise
            future.set_result(view)
        return future.result()

    def refresh(self, dataset_id: str) -> AttitudeView:
        """The view, rebuilt if the dataset's tracks changed since it was made (a new run).

        Called when a page of the view is loaded; keeps the cursor time across a rebuild.
        A dataset that no longer exists has its view stopped (and the error raised).
        """
        with self._lock:
            future = self._views.get(dataset_id)
        if future is None or not future.done() or future.exception() is not None:
            return self.view(dataset_id)
        current = future.result()
        try:
            tracks = self.tracks(dataset_id)
        except (LookupError, InputError):
            self.invalidate(dataset_id)
            raise
        if _same_tracks(current.tracks, tracks):
            return current
        with self._lock:
            if self._views.get(dataset_id) is future:
                del self._views[dataset_id]
        t = current.state().t
        current.close()
        view = self.view(dataset_id, tracks)
        view.set_cursor(t, source="state")
        return view

    def invalidate(self, dataset_id: str) -> None:
        """Stop the view of ``dataset_id`` (its data changed or it was deleted).

        Browsers showing it reconnect and get a fresh view built from ``get_attitude``.
        """
        with self._lock:
            future = self._views.pop(dataset_id, None)
        if future is not None:
            _close_future(future)

    def close(self) -> None:
        """Stop every view (on application shutdown)."""
        with self._lock:
            futures = list(self._views.values())
            self._views.clear()
        for future in futures:
            _close_future(future)


def _same_tracks(a: list[sc.AttitudeTrack], b: list[sc.AttitudeTrack]) -> bool:
    """True when both lists hold the same names with equal times and quaternions."""
    return len(a) == len(b) and all(
        x.name == y.name and np.array_equal(x.t, y.t) and np.array_equal(x.q, y.q, equal_nan=True)
        for x, y in zip(a, b, strict=True)
    )


def _close_future(future: Future[AttitudeView]) -> None:
    """Stop the view of ``future``: now when it is built, else as soon as its builder finishes
    (a delete, a data change or an eviction never waits for a view still being built: the
    delete of a dataset whose 3D view was starting took up to 30 s)."""

    def close(done: Future[AttitudeView]) -> None:
        if done.cancelled() or done.exception() is not None:
            return
        done.result().close()

    future.add_done_callback(close)
