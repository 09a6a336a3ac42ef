"""The float network beside the shipped one: every decision counted, a different answer counted once."""

from __future__ import annotations

from controller.policies import Policy, PolicyInput, TablePolicy
from evaluation.shadow import ShadowedPolicy


class Always(Policy):
    name = "always"

    def __init__(self, answer: int) -> None:
        self.answer = answer

    def decide(self, obs: PolicyInput) -> int:
        return self.answer


def test_answers_as_shipped_and_counts_the_reference_disagreeing():
    shadow = ShadowedPolicy(TablePolicy(), Always(0))
    blocked, clear = PolicyInput((10, 50, 50), 0.0, 1.0), PolicyInput((50, 50, 50), 0.0, 1.0)
    answers = [shadow.decide(obs) for obs in (blocked, clear, blocked)]
    assert answers == [TablePolicy().decide(blocked), 0, TablePolicy().decide(blocked)] and answers[0] != 0
    assert (shadow.decisions, shadow.disagreements, shadow.name) == (3, 2, "table")
