"""The control panel: preset, run buttons, live α/K/target, Ĵ(0)/ρ for the next run.

Every control acts through the run manager (``submit``, ``patch``, ``pause``,
``resume``, ``stop``): the path of the REST API, so each change is validated,
applied at the next control cycle and recorded as an event of the run. Live
changes are debounced (a slider drag or typing becomes one change).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from server.sim.config import PRESETS, RunConfig, Target
from server.view.fields import (
    FieldValues,
    alpha_to_slider,
    config_from_fields,
    describe_error,
    fields_from_config,
    gui_from_target,
    slider_to_alpha,
)
from server.view.protocol import RunManagerLike
from server.view.runs import RunCatalog, RunState
from server.view.widgets import DEFAULT_PRESET, Widgets, set_value

__all__ = ["DEFAULT_PRESET", "ControlPanel"]

Changes = dict[str, Any]


def _is_user(event: viser.GuiEvent[Any]) -> bool:
    """True for a change made in a browser (server-side assignments have no client)."""
    return event.client_id is not None


class ControlPanel(Widgets):
    """The GUI controls, shared by every browser (server-level GUI state).

    Args:
        gui: the server's GUI API.
        manager: the run manager (see `RunManagerLike`).
        catalog: what the view knows about runs (configs of runs started here).
        on_reset: called after Reset (the view clears its plots and shows home).
        debounce_s: a live change is sent once unchanged for this long [s].
        max_delay_s: ... or at the latest this long after it began [s].
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        manager: RunManagerLike,
        catalog: RunCatalog,
        *,
        on_reset: Callable[[], None] = lambda: None,
        debounce_s: float = 0.15,
        max_delay_s: float = 0.5,
    ) -> None:
        self._manager = manager
        self._catalog = catalog
        self._on_reset = on_reset
        self._debounce_s = debounce_s
        self._max_delay_s = max_delay_s
        self._lock = threading.RLock()
        self._state = RunState()
        self._values = fields_from_config(DEFAULT_PRESET, PRESETS[DEFAULT_PRESET][1])
        self._pending: dict[str, tuple[float, float]] = {}
        self._seen_gain: float | None = None
        self._seen_alpha: tuple[float, float, float] | None = None
        self._seen_target: Target | None = None
        self.message_text = ""
        super().__init__(gui)
        for i in range(len(self.alpha_sliders)):
            self.alpha_sliders[i].on_update(self._alpha_slider_cb(i))
            self.alpha_numbers[i].on_update(self._alpha_number_cb(i))
        self.gain.on_update(self._live_cb("gain"))
        self.schedule.on_update(self._live_cb("target"))
        self.target_px.on_update(self._live_cb("target"))
        self.period.on_update(self._live_cb("target"))
        self.preset.on_update(self._preset_cb)
        self.rho.on_update(self._next_cb)
        self.duration.on_update(self._next_cb)
        self.start.on_click(lambda e: self._guarded(self._do_start))
        self.pause.on_click(lambda e: self._guarded(self._do_pause))
        self.resume.on_click(lambda e: self._guarded(self._do_resume))
        self.stop.on_click(lambda e: self._guarded(self._do_stop))
        self.reset.on_click(lambda e: self._guarded(self._do_reset))
        self.show_values(self._values)
        self.sync(RunState())

    def _new_j0_field(self, handle: viser.GuiNumberHandle[float]) -> None:
        handle.on_update(self._next_cb)

    # --- callbacks (viser's thread pool) ---------------------------------------
    def _alpha_slider_cb(self, i: int) -> Callable[[viser.GuiEvent[Any]], None]:
        def cb(event: viser.GuiEvent[Any]) -> None:
            if not _is_user(event):
                return
            with self._lock:
                a = slider_to_alpha(float(self.alpha_sliders[i].value))
                set_value(self.alpha_numbers[i], a)
                self._set_alpha(i, a)

        return cb

    def _alpha_number_cb(self, i: int) -> Callable[[viser.GuiEvent[Any]], None]:
        def cb(event: viser.GuiEvent[Any]) -> None:
            if not _is_user(event):
                return
            with self._lock:
                a = float(self.alpha_numbers[i].value)
                set_value(self.alpha_sliders[i], alpha_to_slider(a))
                self._set_alpha(i, a)

        return cb

    def _set_alpha(self, i: int, a: float) -> None:
        alpha = list(self._values.alpha)
        alpha[i] = a
        self._values = self._values.with_(alpha=(alpha[0], alpha[1], alpha[2]))
        self._queue("alpha")

    def _live_cb(self, key: str) -> Callable[[viser.GuiEvent[Any]], None]:
        def cb(event: viser.GuiEvent[Any]) -> None:
            if not _is_user(event):
                return
            with self._lock:
                self._read_live()
                self._queue(key)

        return cb

    def _read_live(self) -> None:
        schedule = str(self.schedule.value)
        self.period.visible = schedule == "sine"
        self._values = self._values.with_(
            gain=float(self.gain.value),
            schedule=schedule,
            target_px=float(self.target_px.value),
            period_s=float(self.period.value),
        )

    def _next_cb(self, event: viser.GuiEvent[Any]) -> None:
        if not _is_user(event):
            return
        with self._lock:
            self._values = self._values.with_(
                J0=tuple(tuple(float(h.value) for h in row) for row in self.j0),
                rho=float(self.rho.value),
                duration_s=float(self.duration.value),
            )

    def _preset_cb(self, event: viser.GuiEvent[Any]) -> None:
        if not _is_user(event):
            return
        with self._lock:
            name = str(self.preset.value)
            self._values = fields_from_config(name, PRESETS[name][1])
            self.show_values(self._values)
            self._say("")

    def _guarded(self, action: Callable[[], str]) -> None:
        """Run a button action; show its result or error in the message line."""
        with self._lock:
            try:
                self._say(action())
            except Exception as exc:  # every manager error is reported, none crashes the GUI
                self._say(f"⚠ {describe_error(exc)}")

    def _do_start(self) -> str:
        if self._state.live:
            return "⚠ a run is live: stop it first (one live run at a time)"
        config = config_from_fields(self._values)
        run_id = self._manager.submit(config, preset=self._values.preset)
        self._catalog.remember(run_id, self._values.preset, config)
        return f"started run `{run_id[:8]}` ({self._values.preset}, real time)"

    def _live_id(self) -> str:
        if self._state.run_id is None or not self._state.live:
            raise ValueError("no live run")
        return self._state.run_id

    def _do_pause(self) -> str:
        run_id = self._live_id()
        self._manager.pause(run_id)
        return "pausing at the next cycle"

    def _do_resume(self) -> str:
        run_id = self._live_id()
        self._manager.resume(run_id)
        return "resuming at the next cycle"

    def _do_stop(self) -> str:
        self._manager.stop(self._live_id())
        return "stopping at the next cycle"

    def _do_reset(self) -> str:
        if self._state.live and self._state.run_id is not None:
            self._manager.stop(self._state.run_id)
        name = str(self.preset.value)
        self._values = fields_from_config(name, PRESETS[name][1])
        self._pending.clear()
        self.show_values(self._values)
        self._on_reset()
        return f"reset to {name}"

    # --- live changes ------------------------------------------------------------
    def _queue(self, key: str) -> None:
        now = time.monotonic()
        first = self._pending.get(key, (now, now))[0]
        self._pending[key] = (first, now)

    def _payload(self, key: str) -> Changes:
        v = self._values
        if key == "alpha":
            return {"alpha": list(v.alpha)}
        if key == "gain":
            return {"gain": v.gain}
        return {"target": v.target().model_dump()}

    def flush(self, now: float | None = None) -> list[Changes]:
        """Send the live changes that have settled; return what was sent (view thread).

        Without a live run the values only wait for the next Start.
        """
        now = time.monotonic() if now is None else now
        sent: list[Changes] = []
        with self._lock:
            ready = [
                k
                for k, (first, last) in self._pending.items()
                if now - last >= self._debounce_s or now - first >= self._max_delay_s
            ]
            for key in ready:
                del self._pending[key]
                if not self._state.live or self._state.run_id is None:
                    continue
                changes = self._payload(key)
                try:
                    config = self._manager.patch(self._state.run_id, changes)
                except Exception as exc:  # shown in the GUI, like a 409/422 of the REST API
                    self._say(f"⚠ {describe_error(exc)}")
                    continue
                self._catalog.update_config(self._state.run_id, config)
                sent.append(changes)
                self._say(f"applied {', '.join(changes)} at the next cycle")
        return sent

    # --- showing state ---------------------------------------------------------------
    def _say(self, text: str) -> None:
        if text != self.message_text:
            self.message_text = text
            self.message.content = text

    def values(self) -> FieldValues:
        """The current GUI values."""
        with self._lock:
            return self._values

    def sync(self, state: RunState) -> None:
        """Show the followed run's state; adopt changes made elsewhere (view thread)."""
        with self._lock:
            previous = self._state
            self._state = state
            if state.run_id != previous.run_id and state.run_id is not None:
                self._adopt_run(state)
            else:
                self._adopt_live(state)
            self.show_status(state)

    def _adopt_run(self, state: RunState) -> None:
        """A newly followed run: show its values (its config, else its snapshot's α and K)."""
        if state.config is not None:
            name = state.preset if state.preset in PRESETS else self._values.preset
            assert name is not None
            self._values = fields_from_config(name, state.config)
            self.show_values(self._values)
        self._seen_gain = self._seen_alpha = self._seen_target = None
        self._adopt_live(state)

    def _adopt_live(self, state: RunState) -> None:
        """Follow α, K and the target changed by another browser or the REST API.

        Edge-triggered on the run's config (else its snapshot): a value is put
        into the GUI when it changed since the last look and no change of that
        field made here is waiting to be sent.
        """
        if not state.live:
            return
        cfg, snap = state.config, state.snapshot
        if cfg is not None:
            alpha, gain, target = cfg.alpha, cfg.gain, cfg.target
        elif snap is not None:
            alpha, gain, target = snap.alpha, snap.gain, None
        else:
            return
        alpha = (float(alpha[0]), float(alpha[1]), float(alpha[2]))
        if alpha != self._seen_alpha and "alpha" not in self._pending:
            self._seen_alpha = alpha
            self._values = self._values.with_(alpha=alpha)
            for i, a in enumerate(alpha):
                set_value(self.alpha_numbers[i], a)
                set_value(self.alpha_sliders[i], alpha_to_slider(a))
        if float(gain) != self._seen_gain and "gain" not in self._pending:
            self._seen_gain = float(gain)
            self._values = self._values.with_(gain=float(gain))
            set_value(self.gain, min(max(float(gain), 0.001), 1.0))
        if target is not None and target != self._seen_target and "target" not in self._pending:
            self._seen_target = target
            schedule, amount, period = gui_from_target(target)
            self._values = self._values.with_(schedule=schedule, target_px=amount, period_s=period)
            set_value(self.schedule, schedule)
            set_value(self.target_px, min(max(amount, -150.0), 150.0))
            set_value(self.period, period)
            self.period.visible = schedule == "sine"

    def config_for_start(self) -> RunConfig:
        """The config Start would submit now."""
        with self._lock:
            return config_from_fields(self._values)
