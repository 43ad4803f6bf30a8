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
             "and from a free swing.", ("free_swing",), ("1",), ("α, x_c and V of the swing",)),
     PartDef("ii", "Part (ii): the Bode plot and sine tests",
             "The Bode plot of voltage to angle, the coupled natural frequency and damping (eq. 14), and sine "
             "tests at chosen frequencies against the Bode magnitude.", ("sine_test", "bode_sweep"),
             ("2", "3", "4"), ("the Bode plot with the measured points", "α, x_c and V of each sine test")),
     PartDef("iii", "Part (iii): a regulator that damps a tapped pendulum",
             "State feedback by pole placement; the pendulum tapped at π/2 rad/s and damped as fast as the "
             "voltage and the track allow.", ("tap_response",), ("5", "6"),
             ("α, x_c and V, measured and predicted",)),
     PartDef("iv", "Part (iv): integral control, the cart moved 0.5 m",
             "Integral control (eqs. 18-19) moves the cart 0.5 m and settles the pendulum, within the voltage "
             "and track limits.", ("step_response",), ("7", "8"), ("α, x_c and V, measured and predicted",))))

CRANE = LabDef(
    "crane", "Crane anti-sway on the gantry: input shaping", "ip02_spg",
    "The gantry as an overhead crane: how fast can the payload be moved without it swinging? A cart loop moves "
    "the cart and leaves the pendulum free; an input shaper (ZV, ZVD, EI) steps its reference so that the "
    "swings cancel.",
    (PartDef("crane", "Crane anti-sway: the cart moved with an input shaper",
             "Design a shaper from the model's swing or a measured free swing; move the cart 0.5 m shaped and as "
             "a step; compare the sway left, the move's time and the voltage with the twin's; sweep the "
             "pendulum's length to see each shaper's robustness.", ("shaped_move",), ("C",),
             ("α during the move, shaped and as a step", "the sway left against the length error")),))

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
             ("α from upright, x_c and V after the tap, measured and predicted",)),))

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
