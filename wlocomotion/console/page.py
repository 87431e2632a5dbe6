"""``ConsolePage``: what the operator sees besides the 3D view — state, the stop button, live traces.

Built with viser's own GUI elements on the :class:`~newton.viewer.ViewerViser`'s server (markdown for
the state, uPlot charts for the traces, a button), in a panel docked left of the 3D view:

- **state**: phase (waiting, start-up ramp, stand, policy, stopped), the drive mode sent, the safety
  state with the reason of the last stop, time and cycle of the latest data, link counters, the
  latest controller events;
- **stop button**: per browser tab. The first tab that connects is the operator's and holds it; every
  later tab is *read-only* (its button is disabled and says why). When the operator's tab closes, the
  longest-connected remaining tab takes the role over (each change is printed). A press calls
  ``on_stop``, which can only request the controller's own safe stop;
- **traces** of the last ``window_s`` seconds: joint command vs measured angle (one leg, chosen in a
  drop-down shared by all tabs), roll/pitch of the controller's attitude filter vs the shadow's,
  mirroring latency, loop period error, link error counters.
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable

import numpy as np

__all__ = ["ConsolePage", "TraceBuffer"]

_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728")


class TraceBuffer:
    """The last ``window_s`` seconds of samples ``(t, v_0, ..., v_k)`` (t [s] increasing).

    A preallocated ``(capacity, width + 1)`` ring: a page refresh slices it (0.3 ms for the joint trace's
    4000 × 25 values) instead of converting a deque of tuples to an array (5.8 ms).
    """

    def __init__(self, width: int, window_s: float, capacity: int = 4000):
        self.width, self.window_s = int(width), float(window_s)
        self._ring = np.zeros((int(capacity), self.width + 1))
        self.count = 0
        """Samples added so far (the next goes to row ``count % capacity``)."""

    def add(self, t: float, *values: float) -> None:
        if len(values) != self.width or not math.isfinite(t) or not all(math.isfinite(v) for v in values):
            return
        row = self._ring[self.count % len(self._ring)]
        row[0], row[1:] = t, values
        self.count += 1

    @property
    def last_t(self) -> float:
        return float(self._ring[(self.count - 1) % len(self._ring), 0]) if self.count else math.nan

    def arrays(self) -> tuple[np.ndarray, ...]:
        """``width + 1`` 1-D arrays (t first) over the window ending at the latest sample."""
        if not self.count:
            return tuple(np.zeros(1) for _ in range(self.width + 1))
        cap = len(self._ring)
        rows = self._ring[: self.count] if self.count <= cap else np.roll(self._ring, -(self.count % cap), axis=0)
        first = int(np.searchsorted(rows[:, 0], rows[-1, 0] - self.window_s, side="left"))
        return tuple(rows[first:, i].copy() for i in range(self.width + 1))


def _series(*labels: str, dashed: tuple[bool, ...] = (), colors: tuple[str, ...] = _COLORS) -> tuple[dict, ...]:
    out = [{"label": "t [s]"}]
    for i, label in enumerate(labels):
        s = {"label": label, "stroke": colors[i % len(colors)], "width": 1.5}
        if i < len(dashed) and dashed[i]:
            s["dash"] = [6, 4]
        out.append(s)
    return tuple(out)


class ConsolePage:
    """The console's GUI on ``server`` (a ``viser.ViserServer``); see the module docstring.

    Args:
        server: The viser server (``ViewerViser.server``).
        joint_names: ``(N,)`` names, 3 per leg.
        on_stop: Called with the operator's client id when the stop button is pressed; returns the line
            shown to the operator. ``None``: no stop button (a replay).
        on_connect: Called with the client id after each tab connected.
        window_s: Trace window [s].
        out: Where role changes and stop presses are printed.
    """

    def __init__(
        self,
        server,
        joint_names,
        *,
        on_stop: Callable[[int], str] | None,
        on_connect: Callable[[int], None] | None = None,
        window_s: float = 10.0,
        out=None,
    ):
        self.server, self.joint_names, self._on_stop, self._on_connect = server, list(joint_names), on_stop, on_connect
        self._out = sys.stdout if out is None else out
        self._lock = threading.Lock()
        self._clients: dict[int, dict] = {}  # client id -> {"button", "note"} in connection order
        self.operator: int | None = None
        """Client id of the tab that holds the stop button."""
        self.window_s = float(window_s)
        n = len(self.joint_names)
        self.legs: dict[str, list[int]] = {}
        """Leg name (the joint names' prefix, ``LF`` of ``LF_HAA``) → its joint indices."""
        for i, name in enumerate(self.joint_names):
            self.legs.setdefault(name.rsplit("_", 1)[0], []).append(i)
        self.joints = TraceBuffer(2 * n, window_s)
        """(command (N,), measured (N,)) [rad]."""
        self.attitude = TraceBuffer(4, window_s)
        """(roll, pitch of the controller's filter, roll, pitch of the shadow) [deg]."""
        self.latency = TraceBuffer(1, window_s)
        """Largest mirroring latency of the samples mirrored in a cycle [ms]."""
        self.period = TraceBuffer(2, window_s)
        """(|period − nominal|, start error) [µs]."""
        self.link = TraceBuffer(3, window_s)
        """(CRC errors, missing frames, console drops), cumulative."""

        gui = server.gui
        panel = gui.add_panel()
        with panel.add_tab("Operator"):
            self._state = gui.add_markdown("**phase:** waiting for data", order=0.0)
            self._slot = gui.add_folder(None, order=1.0)  # the per-tab stop button goes here
            self._leg = gui.add_dropdown("leg", tuple(self.legs), initial_value=next(iter(self.legs)), order=2.0)
            axes = {"x": {"time": False}}
            self._plots = {
                "joints": gui.add_uplot(
                    *self._joint_data(),
                    title="joint angle [rad]: command (dashed) vs measured",
                    scales=axes,
                    aspect=2.0,
                    order=3.0,
                ),
                "attitude": gui.add_uplot(
                    self.attitude.arrays(),
                    _series(
                        "roll",
                        "pitch",
                        "shadow roll",
                        "shadow pitch",
                        dashed=(False, False, True, True),
                        colors=("#1f77b4", "#ff7f0e", "#1f77b4", "#ff7f0e"),
                    ),
                    title="attitude [deg]: Kalman filter vs shadow",
                    scales=axes,
                    aspect=2.0,
                    order=4.0,
                ),
                "latency": gui.add_uplot(
                    self.latency.arrays(),
                    _series("latency"),
                    title="mirroring latency [ms], largest per cycle",
                    scales=axes,
                    aspect=2.5,
                    order=5.0,
                ),
                "period": gui.add_uplot(
                    self.period.arrays(),
                    _series("|period - nominal|", "start error"),
                    title="loop period error [µs]",
                    scales=axes,
                    aspect=2.5,
                    order=6.0,
                ),
                "link": gui.add_uplot(
                    self.link.arrays(),
                    _series("CRC errors", "missing frames", "console drops"),
                    title="link errors (total)",
                    scales=axes,
                    aspect=2.5,
                    order=7.0,
                ),
            }
        self._plotted_leg = self._leg.value
        panel.dock_left()
        panel.set_width(480)
        self.panel = panel
        gui.main_panel.minimize()  # the viewer's display options: one click away, out of the operator's view
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    # --- traces --------------------------------------------------------------------------------------
    def _joint_data(self):
        """The chosen leg's ``(t, command..., measured...)`` arrays and their series."""
        idx = self.legs[self._leg.value]
        n, k = len(self.joint_names), len(idx)
        arrays = self.joints.arrays()
        data = (arrays[0], *(arrays[1 + i] for i in idx), *(arrays[1 + n + i] for i in idx))
        names = [self.joint_names[i] for i in idx]
        colors = _COLORS[:k] * 2
        return data, _series(*(f"{s} cmd" for s in names), *names, dashed=(True,) * k, colors=colors)

    def refresh(self, state_markdown: str) -> None:
        """Send the state text and every trace's current window to the page."""
        self._state.content = state_markdown
        data, series = self._joint_data()
        if self._leg.value != self._plotted_leg:  # new labels only when the leg changes
            self._plotted_leg = self._leg.value
            self._plots["joints"].series = series
        self._plots["joints"].data = data
        for name in ("attitude", "latency", "period", "link"):
            self._plots[name].data = getattr(self, name).arrays()

    # --- tabs and the stop button --------------------------------------------------------------------
    def _connect(self, client) -> None:
        with self._lock:
            operator = self.operator is None and self._on_stop is not None
            if operator:
                self.operator = client.client_id
            with self._slot:
                button = client.gui.add_button(
                    "Stop robot (safe stop)",
                    color="red",
                    disabled=not operator,
                    hint="HOLD now, then LIMP: the controller's own safe stop",
                )
                note = client.gui.add_markdown(self._note(operator))
            button.on_click(self._pressed)
            self._clients[client.client_id] = {"button": button, "note": note}
        role = "operator (holds the stop button)" if operator else "read-only"
        print(f"console: tab {client.client_id} connected, {role}", file=self._out, flush=True)
        if self._on_connect is not None:
            self._on_connect(client.client_id)

    def _note(self, operator: bool) -> str:
        if self._on_stop is None:
            return "*Replay of a cycle log: there is no robot to stop.*"
        if operator:
            return "This tab is the **operator**: the stop button is live."
        return f"*Read-only view: tab {self.operator} holds the stop button.*"

    def _disconnect(self, client) -> None:
        with self._lock:
            self._clients.pop(client.client_id, None)
            if client.client_id != self.operator:
                print(f"console: tab {client.client_id} (read-only) closed", file=self._out, flush=True)
                return
            self.operator = next(iter(self._clients), None)
            if self.operator is not None:
                handles = self._clients[self.operator]
                handles["button"].disabled = False
                handles["note"].content = self._note(True)
                for cid, other in self._clients.items():
                    if cid != self.operator:
                        other["note"].content = self._note(False)
                nxt = f"tab {self.operator} now holds the stop button"
            else:
                nxt = "the next tab to open gets the stop button"
        print(
            f"console: operator tab {client.client_id} closed; the robot loop goes on under the controller's own "
            f"watchdog and tilt stop; {nxt}",
            file=self._out,
            flush=True,
        )

    def _pressed(self, event) -> None:
        cid = event.client_id
        with self._lock:
            handles = self._clients.get(cid)
            allowed = cid == self.operator and self._on_stop is not None
        if handles is None:
            return
        if not allowed:
            handles["note"].content = "*Refused: this tab is read-only.*"
            print(f"console: stop press from read-only tab {cid} refused", file=self._out, flush=True)
            return
        line = self._on_stop(cid)
        handles["note"].content = line
        print(f"console: stop pressed in tab {cid}: {line}", file=self._out, flush=True)
