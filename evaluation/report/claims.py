"""The evaluation report's text: the headline claims with their tests, and how our setting differs from the paper's."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

from controller.execute import Execution

_CENTRING: Final = Execution()

SETTING_NOTES: Final = f"""## Where our setting differs from the paper's

- World: our own `sim_stub` plant (Regular / Random / Free rooms, 10 % moving obstacles, sonar noise and
  dropouts), not CoppeliaSim; the paper's baseline numbers come from G2RL's grid world [25]. The paper's
  columns are printed beside ours for orientation, not as a like-for-like comparison.
- Kinematics: 0.2 m/s, yaw rate limited to 90°/s. Manoeuvres that turn do so on the spot and the corridor
  class drives on, kept centred ({_CENTRING.centring_cdeg_per_cm / 100:g}° toward the wider side per cm of
  right − left, each side counted up to {_CENTRING.centring_range_cm} cm, at most
  {_CENTRING.centring_max_cdeg / 100:g}°; the paper's 0° when both sides are equal); goal steering is
  rate-limited to 30° per tick (the controller's rule). At 0.2 m/s a manoeuvre turning at 90°/s sweeps a
  circle of 0.36 m radius around its centre and grazes what the sonars saw at 20 cm.
- Execution: the class-based methods (table, MLP, Q-learning, PQLF) are the firmware model itself: the
  controller (`controller.loop.Controller`, in lockstep over an in-memory link) with the policy backend that
  ships — the fixed-point integer network (`fixed`) for MLP and PQLF, the Q-table as a policy backend. The
  controller's arbitration lets them choose the manoeuvre while a sonar is blocked (< 20 cm); while nothing is
  blocked it steers to the goal. A sonar dropout reaches the controller as "no measurement" (0xFFFF), as the
  bench's robot and a sensor node send it, and the controller stops for that tick. Training executes a class
  with the same executor (`controller.execute`) and stops on a dropout tick too (a test drives the controller
  and the training environment side by side).
- Reward (paper's G2RL form): k1 = −0.01 per step, +0.1 per guidance cell advanced, collision k1 + k2 with
  k2 = −1 (the paper's R_obs is "a large negative reward"; a collision ends the episode), goal +1.
- Seeds: trial k of a configuration uses scenario seed k (evaluation, 0–29); development and tuning use
  10 000+ (`--seed-range development`), the confirmation run 20 000+; training episodes use 1 000 000+.
  No choice is made on the evaluation or confirmation seeds.
- Ablation: `<method>-ablated` runs the controller with `arbitrate=False`: the policy's class is executed as
  answered, "clear" while a sonar is blocked included (as deployed, the table's class replaces it and the
  override is counted). The MLP agrees with the table on every clamped input, so MLP-only ablated is the table.
- Planners (what limits each, found on development seeds): two defects of ours were fixed — the sonar guard
  forced a turn away from a near side that the pursuit turned back into on the next tick (a livelock beside
  a wall), and echoes of the mapped static boxes were marked as obstacles, blocking the path along every
  wall. Global re-plans the whole path when a seen obstacle is on the next 1.2 m; Local re-plans a detour
  inside a 2.5 m window (and falls back to Global's plan when there is none); Naïve waits 2 s and then
  re-plans, so moving obstacles that keep crossing its path cost it timeouts (the method's limit). Bug2 has no
  map and three sonars: it follows boundaries with the obstacle on its left and leaves where it meets the
  start–goal line closer to the goal (a heading condition that kept it lapping a box was removed); in
  cluttered rooms the boundary of a cluster is long and it times out (the method's limit).
- Tables 9–10 (energy in kWh and energy cost) are **not reproduced**: they do not belong to a
  robot-navigation task (the figures match an energy-management paper's), and nothing in this plant consumes
  or prices energy. Table 7 (vision comparison) and Table 8 / Fig. 14 (other DRL agents) are not reproduced
  either: they compare against agents we do not have.
"""


def claim_lines(checks: dict[str, Any]) -> list[str]:
    """The headline: each claim's success rates and its two exact tests, named."""
    lines = []
    for c in checks.get("claims", []):
        sa, sb = c["success_a"], c["success_b"]
        lines.append(f"- success {c['a']} {sa['k']}/{sa['n']} ({100 * sa['rate']:.1f} %) vs {c['b']} {sb['k']}/"
                     f"{sb['n']} ({100 * sb['rate']:.1f} %): Fisher exact p = {c['fisher_p']:.3g}, Barnard exact "
                     f"p = {c['barnard_p']:.3g}")  # fmt: skip
    return lines


def report(header: dict[str, Any], sections: Sequence[str], checks: dict[str, Any]) -> str:
    lines = ["# Evaluation", "", f"commit: {header['commit']}", "",
             f"trials per configuration: {header['trials']}; wall time {header['seconds']:.0f} s "
             f"(training {header['train_seconds']:.0f} s, trials {header['trial_seconds']:.0f} s) on "
             f"{header['workers']} worker(s); scenario seeds {header['seeds']}", "",
             "Methods run in-process on the sim_stub plant (not over the bus); the class methods through the "
             "controller with the shipped (fixed-point) policy.", ""]  # fmt: skip
    lines += claim_lines(checks)
    if checks:
        over = checks["free_static_collisions_over_5pct"]
        lines += [f"- PQLF's success higher than ablated Q-learning-only and MLP-only: {checks['pqlf_beats_ablations']}"
                  f" (significant at the 5 % level by Fisher's exact test: "
                  f"{checks['pqlf_beats_ablations_significantly']})",
                  f"- the paper's recipe (pqlf-paper) higher than them: {checks['pqlf_paper_beats_ablations']}"
                  f" (significant: {checks['pqlf_paper_beats_ablations_significantly']})",
                  f"- static collisions ≤ 5 % in every Free configuration, every method: "
                  f"{checks['free_static_collisions_within_5pct']}"
                  + (f" (over: {', '.join(over)})" if over else ""), ""]  # fmt: skip
    return "\n".join(lines) + "\n" + SETTING_NOTES + "\n" + "\n".join(sections)


def evidence_section(models: Path) -> str:
    """What the shipped PQLF learned: the bins its paired Monte Carlo evidence overruled (``evidence.md``)."""
    path = models / "pqlf" / "evidence.md"
    if not path.is_file():
        return ""
    return (
        "### What PQLF learned (training.pqlf_evidence)\n\nTraining scenarios only (seeds 1 000 000+); every "
        "bin's statistics are in `models/pqlf/evidence.json`.\n\n" + path.read_text()
    )
