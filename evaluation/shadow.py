"""The shipped policy with a reference beside it: how often the two answer differently, decision by decision.

The evaluation runs the fixed-point network (what is flashed) and asks the float network it was quantised
from the same question on every decision, so the report can say on how many of the evaluation's own decisions
the two agree (not only on a uniform sample of states).
"""

from __future__ import annotations

from controller.policies import Policy, PolicyInput


class ShadowedPolicy(Policy):
    """Answers as ``shipped``; ``reference`` is asked too and only counted. One per trial (it keeps counts)."""

    def __init__(self, shipped: Policy, reference: Policy) -> None:
        self.shipped, self.reference = shipped, reference
        self.name = shipped.name
        self.decisions = 0
        self.disagreements = 0

    def decide(self, obs: PolicyInput) -> int:
        answer = self.shipped.decide(obs)
        self.decisions += 1
        self.disagreements += int(self.reference.decide(obs) != answer)
        return answer
