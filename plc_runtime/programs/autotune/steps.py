"""The session's steps and its plan: which step follows which, in one place.

The session walks a plan of (step, label) pairs; the label says which parameters the
step is about (``old``, ``new``, ``classic``)::

    SETTLE initial → VALIDATE old → SETTLE old → [WAIT new] → AUTOTUNE new
    → IDENTIFY new → CONFIRM new → SETTLE new → VALIDATE new
    [→ SETTLE new → AUTOTUNE classic → CONFIRM classic → SETTLE classic → VALIDATE classic]
    → FINISH

``WAIT`` only with ``start: operator``, the classic baseline only with ``classic: true``.
A step moves on in three ways only: to the next step of the plan (:meth:`Plan.advance`),
over IDENTIFY when RelAuto's certain answer already is the identification
(:meth:`Plan.skip`), or straight to FINISH when the session ends early
(:meth:`Plan.end_early`: an abort, a fault, a worker error, a refusal). A step's scan
says which with a :data:`Transition`; the session makes it in one method. The values of
:class:`Step` are what the faceplate, the HMI, result.json's notes and the console show.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum


class Step(StrEnum):
    """A step of the session (its value is the name the operator sees)."""

    SETTLE = "SETTLE"        # the loop settles with the parameters in force
    VALIDATE = "VALIDATE"    # set-point and load test of the parameters in force
    WAIT = "WAIT"            # the experiment waits for the operator's start
    AUTOTUNE = "AUTOTUNE"    # the relay experiment drives the PID in TUNING
    IDENTIFY = "IDENTIFY"    # the experiment is with the identification worker
    CONFIRM = "CONFIRM"      # the suggestion is applied (at once, or on confirmation)
    FINISH = "FINISH"        # the proposed parameters in force; the run stops


PlanEntry = tuple[Step, str]


def session_plan(*, operator_start: bool, classic: bool) -> list[PlanEntry]:
    """The steps of a whole session (see module doc)."""
    plan = [(Step.SETTLE, "initial"), (Step.VALIDATE, "old"), (Step.SETTLE, "old"),
            (Step.AUTOTUNE, "new"), (Step.IDENTIFY, "new"), (Step.CONFIRM, "new"),
            (Step.SETTLE, "new"), (Step.VALIDATE, "new")]
    if operator_start:
        plan.insert(3, (Step.WAIT, "new"))
    if classic:
        plan += [(Step.SETTLE, "new"), (Step.AUTOTUNE, "classic"), (Step.CONFIRM, "classic"),
                 (Step.SETTLE, "classic"), (Step.VALIDATE, "classic")]
    return plan + [(Step.FINISH, "")]


class Plan:
    """The steps still ahead, the current one first; ``plan[0]`` is (step, label)."""

    def __init__(self, *, operator_start: bool, classic: bool) -> None:
        self._steps = session_plan(operator_start=operator_start, classic=classic)

    def __getitem__(self, i: int) -> PlanEntry:
        return self._steps[i]

    def __len__(self) -> int:
        return len(self._steps)

    def __iter__(self) -> Iterator[PlanEntry]:
        return iter(self._steps)

    @property
    def step(self) -> Step:
        return self._steps[0][0]

    @property
    def label(self) -> str:
        return self._steps[0][1]

    def advance(self) -> PlanEntry:
        """The next step of the plan becomes the current one."""
        self._steps.pop(0)
        return self._steps[0]

    def skip(self, step: Step) -> None:
        """Leave out the step after the current one when it is ``step``."""
        if len(self._steps) > 1 and self._steps[1][0] == step:
            self._steps.pop(1)

    def end_early(self) -> None:
        """Nothing but FINISH follows the current step (the session ends early)."""
        self._steps = [self._steps[0], (Step.FINISH, "")]

    def remaining(self, in_step_s: float, length: dict[Step, float]) -> float:
        """Task time the known steps still take, ``in_step_s`` into the current one
        (``length``: of a step; others, an experiment whose length is not known in advance,
        count as 0, so the figure is a lower bound)."""
        total = 0.0
        for k, (step, _) in enumerate(self._steps):
            d = length.get(step, 0.0)
            total += max(0.0, d - in_step_s) if k == 0 else d
        return total

    def names(self) -> list[str]:
        """``["SETTLE initial", ...]``: the plan as the faceplate lists it."""
        return [f"{s.value} {label}".strip() for s, label in self._steps]


@dataclass(frozen=True)
class Next:
    """The step is done: the plan's next step follows (``note``: on the console line;
    ``skip``: a step left out when it comes next)."""

    note: str = ""
    skip: Step | None = None


@dataclass(frozen=True)
class EndEarly:
    """The session ends with the parameters in force: ``reason`` is result.json's ``end``,
    ``note`` goes to the notes."""

    reason: str
    note: str = ""


Transition = Next | EndEarly | None  # None: the step goes on


SETTLE, VALIDATE, WAIT = Step.SETTLE, Step.VALIDATE, Step.WAIT
AUTOTUNE, IDENTIFY, CONFIRM, FINISH = Step.AUTOTUNE, Step.IDENTIFY, Step.CONFIRM, Step.FINISH

__all__ = ["Step", "PlanEntry", "Plan", "session_plan", "Next", "EndEarly", "Transition",
           "SETTLE", "VALIDATE", "WAIT", "AUTOTUNE", "IDENTIFY", "CONFIRM", "FINISH"]
