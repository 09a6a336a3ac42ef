"""PIL in batches: recorded host-step trials replayed in one QEMU boot answer byte for byte as the host step."""

from __future__ import annotations

import shutil
from dataclasses import replace

import pytest

from controller.errors import LinkError
from controller.policies import TablePolicy
from hil.firmware.pil_batch import RecordedTrial, differing_ticks, run_batch, run_parallel, split_answers
from hil.firmware.step import recording
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec

pytestmark = pytest.mark.skipif(
    shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None,
    reason="qemu-system-arm or arm-none-eabi-gcc missing (Debian qemu-system-arm, gcc-arm-none-eabi; make setup)",
)


def recorded(link: str, seeds: range, steps: int = 200) -> list[RecordedTrial]:
    trials: list[RecordedTrial] = []
    for seed in seeds:
        spec = TrialSpec("free", 50, seed, link, step_limit=steps, stop_at_goal=False, firmware="host")
        with recording() as one:
            run_lockstep(spec, TablePolicy())
        trials += one
    return trials


@pytest.mark.parametrize("firmware", ["qemu-m4", "qemu-m0"])
@pytest.mark.parametrize("link", ["can", "serial"])
def test_a_batch_answers_every_tick_as_the_host_step(firmware: str, link: str) -> None:
    trials = recorded(link, range(2))
    answers = run_batch(trials, firmware)
    assert [len(a) for a in answers] == [200, 200]
    assert all(differing_ticks(t, a) == [] for t, a in zip(trials, answers, strict=True))
    assert len({a[-1] for a in answers}) == 2  # two scenarios, two endings: the 'C' reset between them worked


def test_a_changed_answer_or_input_is_counted_where_it_differs() -> None:
    trial = recorded("can", range(1), steps=60)[0]
    honest = run_batch([trial], "qemu-m0")[0]
    forged = list(trial.answers)
    forged[30] = forged[30][:-1] + bytes((forged[30][-1] ^ 1,))  # the decision's fault bits
    assert differing_ticks(replace(trial, answers=forged), honest) == [30]
    assert differing_ticks(trial, honest[:50]) == list(range(50, 60))
    silent = replace(trial, ticks=[*trial.ticks[:20], *[b"F\x00\x00"] * 40])  # the sensors fall silent at 20
    assert differing_ticks(trial, run_batch([silent], "qemu-m0")[0])[0] >= 20


def test_parallel_instances_answer_as_one() -> None:
    trials = recorded("serial", range(3), steps=80)
    assert run_parallel(trials, "qemu-m4", instances=2) == run_batch(trials, "qemu-m4")


def test_a_torn_or_refused_answer_is_an_error() -> None:
    with pytest.raises(LinkError, match="could not step"):
        split_answers(b"ET")
    with pytest.raises(LinkError, match="end inside"):
        split_answers(b"R\x02ab" + bytes(5))
    too_big = RecordedTrial(bytes(recorded("serial", range(1), steps=1)[0].config), [b"T\x00\x20" + bytes(8192)], [])
    with pytest.raises(LinkError, match="could not step"):
        run_batch([too_big], "qemu-m4")
