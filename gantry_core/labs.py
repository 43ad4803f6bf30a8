"""The labs a rig can run, as data: each lab's parts, with the runs (plans) that measure them, the report's
tables they fill and the plots they draw.

The report takes its parts, titles and which run belongs where from here, and ``GET /api/labs`` serves it
(with each run's inputs and their bounds, from the server's own schemas). A new lab on the same rig is a new
entry here plus the plans it names.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class PartDef:
    """One part of a lab: what the student does, the runs that measure it, the report's tables and plots."""

    key: str  # "i", ..., or "crane": the report's and the discussion's key
    title: str
    text: str
    plans: tuple[str, ...]
    tables: tuple[str, ...]  # the report's table numbers
    plots: tuple[str, ...]
    # what to do next on the page, step by step: the page's guide for the part and the student's guide
    # (docs/student.md) both show these; **bold** names a control on the page
    steps: tuple[str, ...] = ()


@dataclass(frozen=True)
class LabDef:
    key: str
    title: str
    rig: str  # the rig kind it runs on
    text: str
    parts: tuple[PartDef, ...]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


GANTRY = LabDef(
    "gantry", "The IP02 gantry: model, frequency response, regulator and integral control", "ip02_spg",
    "The course's lab: the model and its natural frequency, the Bode plot of voltage to angle, a state-feedback "
    "regulator by pole placement that damps a tapped pendulum, and an integral controller that moves the cart "
    "0.5 m.",
    (PartDef("i", "Part (i): the pendulum's natural frequency",
             "The equations of motion and the state space; the pendulum's natural frequency in theory (eq. 11) "
             "and from a free swing.", ("free_swing",), ("1",), ("α, x_c and V of the swing",),
             ("Choose the pendulum and press **Update model**: A, B and eq. (11)'s ω_p are shown for it.",
              "Start a session: **Start twin session**, or **Start hardware session** on the board.",
              "Set the release angle and the length, then **Run free swing** (on a board, swing the pendulum by "
              "hand when told).",
              "Compare the measured ω_p with eq. (11)'s in Table 1.")),
     PartDef("ii", "Part (ii): the Bode plot and sine tests",
             "The Bode plot of voltage to angle, the coupled natural frequency and damping (eq. 14), and sine "
             "tests at chosen frequencies against the Bode magnitude.", ("sine_test", "bode_sweep"),
             ("2", "3", "4"), ("the Bode plot with the measured points", "α, x_c and V of each sine test"),
             ("Read the coupled ω_n at the Bode plot's peak (part (i) gives ω_n and ζ by eq. 14).",
              "Choose an amplitude and a frequency (**3 rad/s**, **ω_n** or **7 rad/s**) and **Run sine test**: "
              "the measured gain and phase are a cross on the plot.",
              "Or **Run sweep**: one sine test per frequency (with its amplitude left empty, the largest the track "
              "allows at every point).",
              "Compare each measured gain and phase with the Bode plot's in Table 4.")),
     PartDef("iii", "Part (iii): a regulator that damps a tapped pendulum",
             "State feedback by pole placement; the pendulum tapped at π/2 rad/s and damped as fast as the "
             "voltage and the track allow.", ("tap_response",), ("5", "6"),
             ("α, x_c and V, measured and predicted",),
             ("Type the poles (a complex pole's conjugate is added), or use **Poles from spec**, and press "
              "**Compute gains and predict**: K and the twin's predicted tap response.",
              "Change the poles until the prediction settles fast within the voltage and the track; a warning "
              "says what a design breaks.",
              "**Run: regulate, then tap**: the run centres the cart, regulates and taps the pendulum.",
              "Compare the measured response with the prediction (Tables 5-6); **Replay the run beside its "
              "prediction** to watch both.")),
     PartDef("iv", "Part (iv): integral control, the cart moved 0.5 m",
             "Integral control (eqs. 18-19) moves the cart 0.5 m and settles the pendulum, within the voltage "
             "and track limits.", ("step_response",), ("7", "8"), ("α, x_c and V, measured and predicted",),
             ("Type the poles, the target and the start (**from**), and press **Compute gains and predict**.",
              "**Run: move the cart**: the cart is moved to the start, then to the target.",
              "Compare the overshoot, the settling and the final x_c with the prediction (Tables 7-8).",
              "Write each part's discussion in the field at its end; the bar under the session has the report "
              "(PDF, HTML, Jupyter, zip).")),))

CRANE = LabDef(
    "crane", "Crane anti-sway on the gantry: input shaping", "ip02_spg",
    "The gantry as an overhead crane: how fast can the payload be moved without it swinging? A cart loop moves "
    "the cart and leaves the pendulum free; an input shaper (ZV, ZVD, EI) steps its reference so that the "
    "swings cancel.",
    (PartDef("crane", "Crane anti-sway: the cart moved with an input shaper",
             "Design a shaper from the model's swing or a measured free swing; move the cart 0.5 m shaped and as "
             "a step; compare the sway left, the move's time and the voltage with the twin's; sweep the "
             "pendulum's length to see each shaper's robustness.", ("shaped_move",), ("C",),
             ("α during the move, shaped and as a step", "the sway left against the length error"),
             ("Choose a shaper (ZV, ZVD, EI, or none for a step) and the move's distance.",
              "**Preview on the twin**: the sway left with and without the shaper, and its robustness to the "
              "pendulum's length.",
              "**Run the move** on the session, then again with another shaper, to fill Table C.",
              "**Auto-tune: shaper × cart loop** maps how fast each shaper moves within 1° of sway.")),))

INVERTED = LabDef(
    "inverted", "Balance on the inverted pendulum (SIP)", "ip02_sip",
    "The same IP02 cart with the long pendulum standing up (Quanser's single inverted pendulum): the model "
    "linearised about upright, an LQR with the courseware's weights (or pole placement) that balances it, "
    "engaged within 10 deg of upright, and its recovery from a tap, measured and predicted.",
    (PartDef("balance", "Balance: the inverted pendulum held upright and tapped",
             "Linearise the model about upright; design the balance by LQR (setup_ip02_sip.m: Q = diag(35, 350, "
             "0.1, 0.1), R = 0.02) or pole placement; engage it within 10 deg of upright (the twin starts there; "
             "on a board bring the pendulum up by hand); tap it and compare the recovery with the twin's. A fall "
             "beyond 20 deg, or the travel window, stops the motor.", ("balance_tap",), ("S",),
             ("α from upright, x_c and V after the tap, measured and predicted",),
             ("**Open the inverted pendulum (twin)**: the twin's hand holds it a few degrees from upright.",
              "Set Q and R and **Design the balance (LQR)** (or **Auto-tune Q and R**).",
              "**Balance**, then **Tap π/2 rad/s**; **Stop and raise it again** to start over.",
              "**Run the balance test**: the tap's recovery measured beside the twin's, in Table S.")),))

LABS: dict[str, LabDef] = {lab.key: lab for lab in (GANTRY, CRANE, INVERTED)}


def part_of_plan() -> dict[str, str]:
    """Which part each run's plan measures, over every lab.

    Examples
    --------
    >>> part_of_plan()["bode_sweep"], part_of_plan()["shaped_move"]
    ('ii', 'crane')
    """
    return {plan: part.key for lab in LABS.values() for part in lab.parts for plan in part.plans}


def part_titles() -> dict[str, str]:
    """Each part's title, by its key, over every lab.

    Examples
    --------
    >>> part_titles()["iv"]
    'Part (iv): integral control, the cart moved 0.5 m'
    """
    return {part.key: part.title for lab in LABS.values() for part in lab.parts}
