"""The control panel: preset, run buttons, live α/K/target, method/Ĵ(0)/ρ for the next run.

Every control acts through the run manager (``submit``, ``patch``, ``pause``,
``resume``, ``stop``): the path of the REST API, so each change is validated,
applied at the next control cycle and recorded as an event of the run. Live
changes are debounced (a slider drag or typing becomes one change).

What the panel shows is what is used: Start and every live change read the
fields themselves. A box holding invalid text (α, K) is reported under the
fields, naming the field and its range, and is never applied; Start refuses
until it is fixed. Picking a preset (again) puts its values into every field;
while the fields differ from it, the dropdown says "<preset> (modified)".
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any, cast

import viser

from server.sim.config import PRESETS, RunConfig
from server.sim.types import RunStatus
from server.view.fields import (
    ALPHA_LOG_MAX,
    ALPHA_LOG_OFF,
    ALPHA_LOG_STEP,
    FieldError,
    FieldValues,
    Schedule,
    alpha_to_slider,
    changed_fields,
    config_from_fields,
    describe_error,
    fields_from_config,
    format_number,
    gui_from_target,
    parse_alpha,
    parse_gain,
    preset_fields,
    slider_to_alpha,
    target_from_gui,
)
from server.view.markup import Md, md_escape, md_text
from server.view.protocol import RunManagerLike
from server.view.runs import PAUSED, RunCatalog, RunState
from server.view.widgets import (
    DEFAULT_PRESET,
    Widgets,
    gain_to_slider,
    preset_of_choice,
    set_value,
)

_PAUSING = "pausing at the next cycle"
_RESUMING = "resuming at the next cycle"
_ARRIVED: dict[str, str] = {_PAUSING: PAUSED, _RESUMING: RunStatus.RUNNING}
"""A message about a status to come → the status that ends it (`ControlPanel.sync`)."""

__all__ = ["DEFAULT_PRESET", "ControlPanel"]

Changes = dict[str, Any]


def _is_user(event: viser.GuiEvent[Any]) -> bool:
    """True for a change made in a browser (server-side assignments have no client)."""
    return event.client_id is not None


def _parses_to(text: str, value: float, parse: Callable[[str], float]) -> bool:
    """Whether a box's text already reads as ``value`` (then it is left as typed)."""
    try:
        return parse(text) == value
    except FieldError:
        return False


class ControlPanel(Widgets):
    """The GUI controls, shared by every browser (server-level GUI state).

    Args:
        gui: the server's GUI API.
        manager: the run manager (see `RunManagerLike`).
        catalog: what the view knows about runs (configs of runs started here).
        on_reset: called on Reset (in the clicking browser's callback thread) instead of
            resetting at once: the owner then calls `reset_to_preset` from its own thread
            with the state it shows (the view does, before its next look at the runs).
            None: Reset acts at once on the state last synced.
        debounce_s: a live change is sent once unchanged for this long [s].
        max_delay_s: ... or at the latest this long after it began [s].
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        manager: RunManagerLike,
        catalog: RunCatalog,
        *,
        on_reset: Callable[[], None] | None = None,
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
        self._presets = {name: preset_fields(name) for name in PRESETS}
        self._preset = DEFAULT_PRESET
        initial = self._presets[DEFAULT_PRESET]
        self._shape = (initial.features, initial.joints)
        self._errors: dict[str, str] = {}
        self._pending: dict[str, tuple[float, float]] = {}
        self._seen_gain: float | None = None
        self._seen_alpha: tuple[float, float, float] | None = None
        self._seen_target: Any = None
        self.message_text = ""
        """The Run folder's message line (results of the buttons and live changes)."""
        self.input_text = ""
        """Why typed values are not used, as shown below their boxes (empty when all are).

        Plain text that may quote what a client typed, not escaped: never put it in a
        markdown element as it is (the notes shown pass through ``md_escape``)."""
        self.changed: list[str] = []
        """Fields that differ from the chosen preset (empty: the panel shows the preset)."""
        self._message_is_run = False
        super().__init__(gui)
        for i in range(len(self.alpha_sliders)):
            self.alpha_sliders[i].on_update(self._alpha_slider_cb(i))
            self.alpha_boxes[i].on_update(self._alpha_box_cb(i))
        self.gain_slider.on_update(self._gain_slider_cb)
        self.gain.on_update(self._gain_box_cb)
        self.schedule.on_update(self._target_cb)
        self.target_px.on_update(self._target_cb)
        self.period.on_update(self._target_cb)
        self.preset.on_update(self._preset_cb)
        self.rho.on_update(self._next_cb)
        self.duration.on_update(self._next_cb)
        self.method.on_update(self._method_cb)
        self.feedforward.on_update(self._next_cb)
        self.start.on_click(lambda e: self._guarded(self._do_start))
        self.pause.on_click(lambda e: self._guarded(self._do_pause))
        self.resume.on_click(lambda e: self._guarded(self._do_resume))
        self.stop.on_click(lambda e: self._guarded(self._do_stop))
        self.reset.on_click(lambda e: self._reset_clicked())
        self._load(initial)
        self.sync(RunState())

    def _new_j0_field(self, handle: viser.GuiNumberHandle[float]) -> None:
        handle.on_update(self._next_cb)

    # --- reading the fields ----------------------------------------------------------
    def _read_alpha(self) -> tuple[float, float, float]:
        values, errors = [], []
        for i, box in enumerate(self.alpha_boxes):
            try:
                values.append(parse_alpha(str(box.value), i))
            except FieldError as exc:
                errors.append(exc)
        if errors:
            raise FieldError(", ".join(e.field for e in errors), "; ".join(map(str, errors)))
        return (values[0], values[1], values[2])

    def _read_gain(self) -> float:
        return parse_gain(str(self.gain.value))

    def read_values(self) -> FieldValues:
        """The values the panel shows now (what Start submits).

        Raises:
            FieldError: an α or K box holds invalid text (the message names each).
        """
        with self._lock:
            errors: list[FieldError] = []
            alpha, gain = (0.0, 0.0, 0.0), 0.0
            try:
                alpha = self._read_alpha()
            except FieldError as exc:
                errors.append(exc)
            try:
                gain = self._read_gain()
            except FieldError as exc:
                errors.append(exc)
            if errors:
                raise FieldError(", ".join(e.field for e in errors), "; ".join(map(str, errors)))
            return FieldValues(
                preset=self._preset,
                alpha=alpha,
                gain=gain,
                schedule=cast(Schedule, str(self.schedule.value)),
                target_px=float(self.target_px.value),
                period_s=float(self.period.value),
                J0=tuple(tuple(float(h.value) for h in row) for row in self.j0),
                rho=float(self.rho.value),
                duration_s=float(self.duration.value),
                features=self._shape[0],
                joints=self._shape[1],
                method=str(self.method.value),
                feedforward=bool(self.feedforward.value),
            )

    def values(self) -> FieldValues:
        """The current GUI values (see `read_values`)."""
        return self.read_values()

    def config_for_start(self) -> RunConfig:
        """The config Start would submit now."""
        return config_from_fields(self.read_values())

    # --- showing values ----------------------------------------------------------------
    def _load(self, values: FieldValues) -> None:
        """Show ``values`` in every field; they become the chosen preset's starting point."""
        self._preset = values.preset
        self._shape = (values.features, values.joints)
        self._errors.clear()
        self.show_values(values)
        self._show_errors()
        self._refresh_preset()

    def _refresh_preset(self) -> None:
        """Mark the dropdown "(modified)" and list the fields that differ from the preset."""
        try:
            changed = changed_fields(self.read_values(), self._presets[self._preset])
        except FieldError as exc:
            changed = [f"{exc.field} (invalid)"]
        self.changed = changed
        self.show_preset(self._preset, changed)

    def _show_errors(self) -> None:
        """Show each invalid box's message right below it; hide the others'."""
        for key, note in self.field_notes.items():
            text = f"⚠ {md_escape(self._errors[key])}; not applied." if key in self._errors else ""
            if note.content != text:
                note.content = text
            if note.visible != bool(text):
                note.visible = bool(text)
        self.input_text = "\n\n".join(
            f"⚠ {msg}; not applied." for key, msg in sorted(self._errors.items())
        )

    def _after_edit(self) -> None:
        self._show_errors()
        self._refresh_preset()

    def _show_alpha(self, i: int, a: float) -> None:
        """Put α_{i+1} = ``a`` into its box (unless it already reads so) and its slider."""
        box = self.alpha_boxes[i]
        if not _parses_to(str(box.value), a, lambda t: parse_alpha(t, i)):
            set_value(box, format_number(a))
        self._errors.pop(f"alpha{i}", None)
        set_value(self.alpha_sliders[i], alpha_to_slider(a))

    def _show_gain(self, gain: float) -> None:
        if not _parses_to(str(self.gain.value), gain, parse_gain):
            set_value(self.gain, format_number(gain))
        self._errors.pop("gain", None)
        set_value(self.gain_slider, gain_to_slider(gain))

    # --- callbacks (viser's thread pool) ---------------------------------------
    def _alpha_slider_cb(self, i: int) -> Callable[[viser.GuiEvent[Any]], None]:
        def cb(event: viser.GuiEvent[Any]) -> None:
            if not _is_user(event):
                return
            with self._lock:
                position = float(self.alpha_sliders[i].value)
                half = ALPHA_LOG_STEP / 2
                if not ALPHA_LOG_OFF - half <= position <= ALPHA_LOG_MAX + half:
                    # typed into the slider's own box: refuse, put the slider back
                    self._errors[f"alpha{i}"] = (
                        f"log₁₀ α{i + 1} box: {position:g} is out of range (allowed "
                        f"{ALPHA_LOG_OFF:g} … {ALPHA_LOG_MAX:g}; {ALPHA_LOG_OFF:g} = off)"
                    )
                    self._restore_alpha_slider(i)
                else:
                    a = slider_to_alpha(position)
                    set_value(self.alpha_boxes[i], format_number(a))
                    self._errors.pop(f"alpha{i}", None)
                    self._queue("alpha")
                self._after_edit()

        return cb

    def _restore_alpha_slider(self, i: int) -> None:
        try:
            position = alpha_to_slider(parse_alpha(str(self.alpha_boxes[i].value), i))
        except FieldError:
            position = ALPHA_LOG_OFF
        set_value(self.alpha_sliders[i], position)

    def _alpha_box_cb(self, i: int) -> Callable[[viser.GuiEvent[Any]], None]:
        def cb(event: viser.GuiEvent[Any]) -> None:
            if not _is_user(event):
                return
            with self._lock:
                try:
                    a = parse_alpha(str(self.alpha_boxes[i].value), i)
                except FieldError as exc:
                    self._errors[f"alpha{i}"] = str(exc)
                else:
                    self._errors.pop(f"alpha{i}", None)
                    set_value(self.alpha_sliders[i], alpha_to_slider(a))
                    self._queue("alpha")
                self._after_edit()

        return cb

    def _gain_slider_cb(self, event: viser.GuiEvent[Any]) -> None:
        if not _is_user(event):
            return
        with self._lock:
            gain = round(float(self.gain_slider.value), 6)
            try:  # the slider's own box takes typed numbers too
                parse_gain(format_number(gain))
            except FieldError as exc:
                self._errors["gain"] = f"{exc} (typed into the K slider's box)"
                with contextlib.suppress(FieldError):  # back to the value the K box shows
                    set_value(self.gain_slider, gain_to_slider(self._read_gain()))
            else:
                set_value(self.gain, format_number(gain))
                self._errors.pop("gain", None)
                self._queue("gain")
            self._after_edit()

    def _gain_box_cb(self, event: viser.GuiEvent[Any]) -> None:
        if not _is_user(event):
            return
        with self._lock:
            try:
                gain = parse_gain(str(self.gain.value))
            except FieldError as exc:
                self._errors["gain"] = str(exc)
            else:
                self._errors.pop("gain", None)
                set_value(self.gain_slider, gain_to_slider(gain))
                self._queue("gain")
            self._after_edit()

    def _target_cb(self, event: viser.GuiEvent[Any]) -> None:
        if not _is_user(event):
            return
        with self._lock:
            self.period.visible = str(self.schedule.value) == "sine"
            self._queue("target")
            self._refresh_preset()

    def _next_cb(self, event: viser.GuiEvent[Any]) -> None:
        if not _is_user(event):
            return
        with self._lock:
            self._refresh_preset()

    def _method_cb(self, event: viser.GuiEvent[Any]) -> None:
        """A new method for the next run: α applies to the paper's only (greyed otherwise)."""
        self._next_cb(event)
        with self._lock:
            self.show_status(self._state)

    def _preset_cb(self, event: viser.GuiEvent[Any]) -> None:
        if not _is_user(event):
            return
        with self._lock:
            name, modified = preset_of_choice(str(self.preset.value))
            if modified or name not in self._presets:  # the "(modified)" entry: keep the fields
                self._refresh_preset()
                return
            self._pending.clear()
            self._load(self._presets[name])
            self._say("")

    def _guarded(self, action: Callable[[], str], *, about_run: bool = True) -> None:
        """Run a button action; show its result or error in the message line."""
        with self._lock:
            try:
                self._say(action(), about_run=about_run)
            except Exception as exc:  # every manager error is reported, none crashes the GUI
                self._say(f"⚠ {describe_error(exc)}", about_run=about_run)  # escaped by _say

    def _do_start(self) -> str:
        if self._state.live:
            return "⚠ a run is live: stop it first (one live run at a time)"
        try:
            values = self.read_values()
        except FieldError as exc:
            return f"⚠ not started: {exc}"  # plain text: _say escapes it
        config = config_from_fields(values)
        run_id = self._manager.submit(config, preset=values.preset)
        self._catalog.remember(run_id, values.preset, config)
        label = values.preset
        changed = changed_fields(values, self._presets[values.preset])
        if changed:
            label += f", modified: {', '.join(changed)}"
        return Md(f"started run `{run_id[:8]}` ({md_escape(label)}, real time)")

    def _live_id(self) -> str:
        if self._state.run_id is None or not self._state.live:
            raise ValueError("no live run")
        return self._state.run_id

    def _do_pause(self) -> str:
        run_id = self._live_id()
        self._manager.pause(run_id)
        return _PAUSING

    def _do_resume(self) -> str:
        run_id = self._live_id()
        self._manager.resume(run_id)
        return _RESUMING

    def _do_stop(self) -> str:
        self._manager.stop(self._live_id())
        return "stopping at the next cycle"

    def _reset_clicked(self) -> None:
        with self._lock:
            self._pending.clear()  # a change typed before Reset is never sent
        if self._on_reset is None:
            self.reset_to_preset(self._state)
        else:
            self._on_reset()

    def reset_to_preset(self, state: RunState) -> None:
        """Reset: put the chosen preset's values back in every field, and stop ``state``'s
        run if it is live (the run the caller shows; the panel then follows no run until
        the next `sync`)."""
        self._guarded(lambda: self._do_reset(state), about_run=False)

    def _do_reset(self, state: RunState) -> str:
        name = self._preset
        self._pending.clear()
        self._load(self._presets[name])
        self._state = RunState()
        if state.live and state.run_id is not None:
            self._manager.stop(state.run_id)
        return f"reset to {name}"

    # --- live changes ------------------------------------------------------------
    def _queue(self, key: str) -> None:
        now = time.monotonic()
        first = self._pending.get(key, (now, now))[0]
        self._pending[key] = (first, now)

    def _payload(self, key: str) -> Changes:
        """The change of ``key`` as the fields show it (raises FieldError for invalid text)."""
        if key == "alpha":
            return {"alpha": list(self._read_alpha())}
        if key == "gain":
            return {"gain": self._read_gain()}
        target = target_from_gui(
            str(self.schedule.value),
            float(self.target_px.value),
            float(self.period.value),
            len(self._shape[0]),
        )
        return {"target": target.model_dump()}

    def _unchanged(self, changes: Changes) -> bool:
        """Whether ``changes`` are what the live run already uses."""
        cfg = self._state.config
        if cfg is None:
            return False
        if "alpha" in changes:
            return tuple(changes["alpha"]) == tuple(cfg.alpha)
        if "gain" in changes:
            return bool(changes["gain"] == cfg.gain)
        return bool(changes["target"] == cfg.target.model_dump())

    def flush(self, now: float | None = None) -> list[Changes]:
        """Send the live changes that have settled; return what was sent (view thread).

        Without a live run the values only wait for the next Start. A box with
        invalid text is not sent (its message is shown under the fields), nor is
        a value the run already uses.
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
                try:
                    changes = self._payload(key)
                except FieldError:
                    continue  # already reported under the fields; never applied
                if self._unchanged(changes):
                    continue  # e.g. a typo put right again: no event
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
    def _say(self, text: str, *, about_run: bool = True) -> None:
        """Show ``text`` in the Run folder; ``about_run`` texts are cleared when the run ends.

        Plain text is escaped (it may quote what a client typed); `Md` is shown as markdown.
        """
        self._message_is_run = about_run and bool(text)
        if text != self.message_text:
            self.message_text = str(text)
            self.message.content = md_text(text)

    def sync(self, state: RunState) -> None:
        """Show the followed run's state; adopt changes made elsewhere (view thread)."""
        with self._lock:
            previous = self._state
            self._state = state
            if state.run_id != previous.run_id and state.run_id is not None:
                self._adopt_run(state)
            else:
                self._adopt_live(state)
            if previous.live and not state.live and self._message_is_run:
                self._say("")  # "applied … at the next cycle" is over with the run
            elif _ARRIVED.get(self.message_text) == state.status:
                self._say("")  # "pausing at the next cycle" once the status says paused
            self.show_status(state)

    def _adopt_run(self, state: RunState) -> None:
        """A newly followed run: show its values (its config, else its snapshot's α and K)."""
        if state.config is not None:
            name = state.preset if state.preset in self._presets else self._preset
            assert name is not None
            self._pending.clear()
            self._load(fields_from_config(name, state.config))
        self._seen_gain = self._seen_alpha = self._seen_target = None
        self._adopt_live(state)

    def _adopt_live(self, state: RunState) -> None:
        """Follow α, K and the target changed by another browser or the REST API.

        Edge-triggered on the run's config (else its snapshot): a value is put
        into the GUI when it changed since the last look and no change of that
        field made here is waiting to be sent; a box whose value did not change
        is left as typed.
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
        shown = False
        alpha = (float(alpha[0]), float(alpha[1]), float(alpha[2]))
        if alpha != self._seen_alpha and "alpha" not in self._pending:
            old, self._seen_alpha = self._seen_alpha, alpha
            for i, a in enumerate(alpha):
                if old is None or old[i] != a:
                    self._show_alpha(i, a)
            shown = True
        if float(gain) != self._seen_gain and "gain" not in self._pending:
            self._seen_gain = float(gain)
            self._show_gain(float(gain))
            shown = True
        if target is not None and target != self._seen_target and "target" not in self._pending:
            self._seen_target = target
            schedule, amount, period = gui_from_target(target)
            set_value(self.schedule, schedule)
            set_value(self.target_px, min(max(amount, -150.0), 150.0))
            set_value(self.period, period)
            self.period.visible = schedule == "sine"
            shown = True
        if shown:
            self._after_edit()
