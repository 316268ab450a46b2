"""What the control panel shows: every widget with its label, unit, range and hint.

The behaviour (what a change does) is in `server.view.gui`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import viser

from core import DEFAULT_METHOD, method_class, method_names
from server.sim.config import JOINT_NAMES, PRESETS
from server.view.fields import (
    ALPHA_BOUNDS,
    ALPHA_LOG_MAX,
    ALPHA_LOG_OFF,
    ALPHA_LOG_STEP,
    ALPHA_SLIDER_MAX,
    DURATION_BOUNDS,
    GAIN_MAX,
    PERIOD_BOUNDS,
    RHO_BOUNDS,
    SCHEDULES,
    FieldValues,
    alpha_to_slider,
    format_number,
)
from server.view.markup import md_escape
from server.view.runs import RunState, button_states

__all__ = [
    "DEFAULT_PRESET",
    "DISABLED_SLIDER_BOX_CSS",
    "LIVE_HINT",
    "NEXT_RUN_HINT",
    "Widgets",
    "gain_to_slider",
    "modified_choice",
    "preset_of_choice",
    "set_value",
]

DEFAULT_PRESET = "case3"
"""The preset selected when the view starts."""

ALPHA_LABELS = (
    ("α1 manipulability Φ1 [-]", "Weight of Φ1 (manipulability), eq. (13) [-]"),
    ("α2 joint range Φ2 [deg²]", "Weight of Φ2 (keep ranged joints mid-range), eq. (13) [deg²]"),
    ("α3 torque Φ3 [-]", "Weight of Φ3 (accumulated squared torque), eq. (13) [-]"),
)
ALPHA_MARKS: tuple[tuple[float, str], ...] = (
    (ALPHA_LOG_OFF, "0"),
    (-6.0, "1e-6"),
    (-4.0, "1e-4"),
    (-2.0, "0.01"),
    (0.0, "1"),
    (ALPHA_LOG_MAX, "10"),
)
LIVE_NOTE = (
    "_Applied at the next control cycle; recorded as events. Type exact values into the α and "
    "K boxes (e.g. 2e-5). Each log slider's box shows log₁₀ α; far left (−7) = 0._"
)
GAIN_SLIDER_MIN = 0.001
"""Left end (and step) of the K slider [-]; smaller K can be typed into the box."""
MODIFIED = " (modified)"
"""Suffix of the Preset dropdown's extra entry while the panel differs from the preset."""
NEXT_RUN_HINT = "Sets up the run at t = 0: applies to the next run (stop the live run first)."
LIVE_HINT = "Applies at the next control cycle and is recorded as an event of the run."
J0_MEASURED = (
    "_Ĵ(0) is measured at the start of the run: a small exploratory move of each joint "
    "(the preset's `J0_init`)._"
)


_DISABLED_BOX = (
    '.mantine-Slider-root:has(> .mantine-Slider-trackContainer[data-disabled="true"])'
    " + .mantine-NumberInput-root"
)
DISABLED_SLIDER_BOX_CSS = (
    f"<style>{_DISABLED_BOX} {{ interactivity: inert; pointer-events: none; }}"
    f" {_DISABLED_BOX} input {{ opacity: 0.6; background-color: var(--input-disabled-bg);"
    " color: var(--input-disabled-color); }</style>"
)
"""A page style that makes the number box of a disabled slider inert (not focusable, not
editable) and greyed as Mantine greys a disabled box, like its track.

viser 1.1 disables only a slider's track: its client (``src/viser/client/src/components/
Slider.tsx``) hands ``disabled`` to Mantine's ``Slider`` (line 98) but not to the
``NumberInput`` beside it (lines 100–127), and no other prop or message reaches that box.
The style (sent once, as viser HTML: ``components/Html.tsx`` puts it into the page) picks
the box that follows a disabled track (``data-disabled``), so it follows the track's state
in every browser: the shared sliders of a locked browser (`server.view.lock`), the α
sliders of a method without α, a replay's own sliders. ``interactivity: inert`` needs a
browser that has it (Chromium does); elsewhere only the mouse is kept out. What a box sends
anyway is still refused by the message filter (`server.view.guard`)."""


def set_value(handle: Any, value: Any) -> None:
    """Assign a GUI input's value from the server (shown in every browser; no user event)."""
    handle.value = value


def modified_choice(name: str) -> str:
    """The Preset dropdown's entry for "the panel differs from preset ``name``"."""
    return f"{name}{MODIFIED}"


def preset_of_choice(choice: str) -> tuple[str, bool]:
    """(preset name, modified) of a Preset dropdown entry."""
    if choice.endswith(MODIFIED):
        return choice[: -len(MODIFIED)], True
    return choice, False


def gain_to_slider(gain: float) -> float:
    """The K slider's position for a gain (clipped to the slider, 0.001 … 2)."""
    return min(max(float(gain), GAIN_SLIDER_MIN), GAIN_MAX)


class Widgets:
    """The panel's widgets, in three folders: Run, Live (α, K, target), Next run (Ĵ(0), ρ).

    Args:
        gui: the server's GUI API (shared by every browser).
    """

    def __init__(self, gui: viser.GuiApi) -> None:
        self._gui = gui
        gui.add_html(DISABLED_SLIDER_BOX_CSS)
        with gui.add_folder("Run"):
            self.status_md = gui.add_markdown("**no run** — pick a preset and press Start")
            self.preset = gui.add_dropdown(
                "Preset",
                tuple(PRESETS),
                initial_value=DEFAULT_PRESET,
                hint="The paper's three cases; picking one (again) sets every field below to it. "
                "'… (modified)': the fields differ from the preset. " + NEXT_RUN_HINT,
            )
            self.preset_md = gui.add_markdown(PRESETS[DEFAULT_PRESET][0])
            self.start = gui.add_button("Start", hint="Start a real-time run of the preset")
            self.pause = gui.add_button("Pause", hint="Hold the arm; the run keeps its state")
            self.resume = gui.add_button("Resume")
            self.stop = gui.add_button("Stop", hint="End the live run (status 'stopped')")
            self.reset = gui.add_button(
                "Reset", hint="Stop the live run, restore the preset's values, show the home pose"
            )
            self.message = gui.add_markdown("")
        with gui.add_folder("Live: α, K, target"):
            gui.add_markdown(LIVE_NOTE)
            self.alpha_sliders: list[viser.GuiSliderHandle[float]] = []
            self.alpha_boxes: list[viser.GuiTextHandle] = []
            self.field_notes: dict[str, viser.GuiMarkdownHandle] = {}
            """Below each box: why its text is not used (hidden while it is valid)."""
            for label, hint in ALPHA_LABELS:
                short = f"{label.split()[0]} {label.split()[-1]}"
                self.alpha_sliders.append(
                    gui.add_slider(
                        f"log₁₀ {short}",
                        min=ALPHA_LOG_OFF,
                        max=ALPHA_LOG_MAX,
                        step=ALPHA_LOG_STEP,
                        initial_value=ALPHA_LOG_OFF,
                        marks=ALPHA_MARKS,
                        hint=f"{hint}; log scale: the box beside it shows log₁₀ α (−6 … 1); "
                        f"far left (−7) = 0, off. {LIVE_HINT}",
                    )
                )
                self.alpha_boxes.append(
                    gui.add_text(
                        label,
                        "0",
                        hint=f"{hint}; exact value, α ≥ {ALPHA_BOUNDS[0].lo:g} (the slider ends "
                        f"at {ALPHA_SLIDER_MAX:g}: type larger ones); e.g. 0, 0.5, 2e-5. "
                        f"{LIVE_HINT}",
                    )
                )
                self.field_notes[f"alpha{len(self.alpha_boxes) - 1}"] = gui.add_markdown(
                    "", visible=False
                )
            self.gain_slider = gui.add_slider(
                "K slider [-]",
                min=GAIN_SLIDER_MIN,
                max=GAIN_MAX,
                step=GAIN_SLIDER_MIN,
                initial_value=0.05,
                marks=((GAIN_SLIDER_MIN, "0.001"), (0.5, "0.5"), (1.0, "1"), (GAIN_MAX, "2")),
                hint=f"Gain K of u = −J# K e, eq. (7) [-]. {LIVE_HINT}",
            )
            self.gain = gui.add_text(
                "K gain [-]",
                "0.05",
                hint=f"Gain K of u = −J# K e, eq. (7) [-]; exact value, 0 < K ≤ {GAIN_MAX:g}; "
                f"e.g. 0.05 or 5e-3. {LIVE_HINT}",
            )
            self.field_notes["gain"] = gui.add_markdown("", visible=False)
            self.schedule = gui.add_dropdown(
                "Target schedule",
                SCHEDULES,
                initial_value="paper steps",
                hint="constant: x_d = x(0) + A; paper steps: the paper's schedule 0 → −A → +A → 0; "
                f"sine: x(0) + A sin(2πt/period). {LIVE_HINT}",
            )
            self.target_px = gui.add_slider(
                "Target A [px]",
                min=-150.0,
                max=150.0,
                step=1.0,
                initial_value=60.0,
                hint=f"Offset, peak or amplitude of the target, from x(0) [px]. {LIVE_HINT}",
            )
            self.period = gui.add_number(
                "Sine period [s]",
                10.0,
                min=PERIOD_BOUNDS.inclusive_lo,
                max=PERIOD_BOUNDS.inclusive_hi,
                step=0.5,
                visible=False,
                hint=f"Period of the sine target [s]. {LIVE_HINT}",
            )
        with gui.add_folder("Next run: method, Ĵ(0), ρ"):
            self.next_md = gui.add_markdown("")
            self.method = gui.add_dropdown(
                "Method",
                method_names(),
                initial_value=DEFAULT_METHOD,
                hint="Control law (docs/METHOD.md §Baselines): adaptive_wpinv the paper's; "
                "adaptive_pinv Φ = I; adaptive_gradient_projection Liégeois; adaptive_wln "
                "Chan–Dubey; calibrated_ibvs an oracle given the true Jacobian. " + NEXT_RUN_HINT,
            )
            self.feedforward = gui.add_checkbox(
                "Feed-forward",
                False,
                hint="Add J#·(x_d(k+1) − x_d(k)): a moving target is tracked without lag. "
                + NEXT_RUN_HINT,
            )
            self._j0_folder = gui.add_folder("Ĵ(0) [px/deg]", expand_by_default=True)
            with self._j0_folder:
                self.j0_note = gui.add_markdown(J0_MEASURED, visible=False)
                """Shown instead of the fields when the preset measures Ĵ(0) itself."""
            self.j0: list[list[viser.GuiNumberHandle[float]]] = []
            self.rho = gui.add_number(
                "ρ estimator [deg²]",
                0.5,
                min=RHO_BOUNDS.inclusive_lo,
                max=RHO_BOUNDS.inclusive_hi,
                step=0.01,
                hint=f"ρ of the Broyden update, eq. (3) [deg²]. {NEXT_RUN_HINT}",
            )
            self.duration = gui.add_number(
                "Duration [s]",
                30.0,
                min=DURATION_BOUNDS.inclusive_lo,
                max=DURATION_BOUNDS.inclusive_hi,
                step=1.0,
                hint=f"Length of the run in simulated time [s]. {NEXT_RUN_HINT}",
            )

    def _new_j0_field(self, handle: viser.GuiNumberHandle[float]) -> None:
        """Hook: called for each Ĵ(0) field created (the panel wires its callback)."""

    def build_j0(self, features: list[str], joints: list[int]) -> None:
        """One number field per entry of Ĵ(0) (features × active joints), rebuilt on a new shape;
        none (and a note) with no features: Ĵ(0) is measured at the start of the run."""
        measured = not features
        if self.j0_note.visible != measured:
            self.j0_note.visible = measured
        labels = [
            [f"Ĵ(0) {f}/{JOINT_NAMES[j - 1].upper()} [px/deg]" for j in joints] for f in features
        ]
        if [[h.label for h in row] for row in self.j0] == labels:
            return
        for row in self.j0:
            for h in row:
                h.remove()
        self.j0 = []
        with self._j0_folder:
            for row_labels in labels:
                row = []
                for label in row_labels:
                    h = self._gui.add_number(
                        label,
                        0.0,
                        step=0.01,
                        hint=f"Initial Jacobian estimate [px/deg]. {NEXT_RUN_HINT}",
                    )
                    self._new_j0_field(h)
                    row.append(h)
                self.j0.append(row)

    def show_values(self, v: FieldValues) -> None:
        """Put ``v`` into every field (server-side: no callbacks act on it; see `show_preset`)."""
        for i, a in enumerate(v.alpha):
            set_value(self.alpha_boxes[i], format_number(a))
            set_value(self.alpha_sliders[i], alpha_to_slider(a))
        set_value(self.gain, format_number(v.gain))
        set_value(self.gain_slider, gain_to_slider(v.gain))
        set_value(self.schedule, v.schedule)
        set_value(self.target_px, min(max(v.target_px, -150.0), 150.0))
        set_value(self.period, v.period_s)
        self.period.visible = v.schedule == "sine"
        if v.J0:
            self.build_j0(list(v.features), list(v.joints))
        else:  # measured at the start of the run (J0_init explore): no fields to fill
            self.build_j0([], [])
        for row_h, row_v in zip(self.j0, v.J0, strict=True):
            for h, value in zip(row_h, row_v, strict=True):
                set_value(h, value)
        set_value(self.rho, v.rho)
        set_value(self.duration, v.duration_s)
        set_value(self.method, v.method)
        set_value(self.feedforward, v.feedforward)

    def show_preset(self, name: str, changed: Sequence[str]) -> None:
        """Show the chosen preset and whether the panel differs from it.

        While ``changed`` is not empty the dropdown shows an extra entry
        "<name> (modified)" (so that picking the preset again is a change the
        browser reports) and the note below it lists the changed fields.
        """
        choice = modified_choice(name) if changed else name
        options = (*PRESETS, choice) if changed else tuple(PRESETS)
        if changed:
            if tuple(self.preset.options) != options:
                self.preset.options = options
            set_value(self.preset, choice)
        else:
            set_value(self.preset, choice)
            if tuple(self.preset.options) != options:
                self.preset.options = options
        text = PRESETS[name][0] if name in PRESETS else ""
        if changed:
            text += (
                f"\n\n**✎ modified from {name}:** {', '.join(changed)}. "
                f"Pick {name} again (or Reset) to restore its values."
            )
        if self.preset_md.content != text:
            self.preset_md.content = text

    def show_status(self, state: RunState) -> None:
        """Show the run's status; enable the buttons that apply; lock next-run fields."""
        if state.run_id is None:
            text = "**no run** — pick a preset and press Start"
        else:
            text = f"**{state.status}** · run `{state.run_id[:8]}`"
            if state.preset:  # a saved preset's name: typed by a client
                text += f" ({md_escape(state.preset)})"
            method: str | None = state.config.method if state.config is not None else None
            if method is None and state.snapshot is not None:
                method = state.snapshot.method
            if method is not None:
                oracle = " (oracle)" if method_class(method).oracle else ""
                text += f" · `{method}`{oracle}"
            if state.snapshot is not None:
                dur = f" of {state.config.duration_s:g}" if state.config is not None else ""
                text += f" · t = {state.snapshot.t_s:.2f}{dur} s"
        if self.status_md.content != text:
            self.status_md.content = text
        enabled = button_states(state.status)
        for name, handle in (
            ("start", self.start),
            ("pause", self.pause),
            ("resume", self.resume),
            ("stop", self.stop),
            ("reset", self.reset),
        ):
            if handle.disabled == enabled[name]:
                handle.disabled = not enabled[name]
        locked = state.live
        next_run: list[Any] = [self.preset, self.method, self.feedforward, self.rho, self.duration]
        for field in [*next_run, *(h for r in self.j0 for h in r)]:
            if field.disabled != locked:
                field.disabled = locked
        # α means something to the paper's method only: the live run's, else the next one's
        live_method = state.config.method if locked and state.config is not None else None
        no_alpha = not method_class(live_method or str(self.method.value)).uses_alpha
        alpha_handles: list[Any] = [*self.alpha_sliders, *self.alpha_boxes]
        for box in alpha_handles:
            if box.disabled != no_alpha:
                box.disabled = no_alpha
        note = (
            "_A run is live: the method, Ĵ(0), ρ, duration and the preset set up a run at "
            "t = 0, so they apply to the next run and are locked until this one ends._"
            if locked
            else "_Used by the next Start._"
        )
        if self.next_md.content != note:
            self.next_md.content = note
