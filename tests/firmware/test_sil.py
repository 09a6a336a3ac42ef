"""Software in the loop: the C step in place of the Python step over the same CAN link, same outcome."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from controller.firmware import FirmwareController
from controller.policies import TablePolicy
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec
from hil.wire.faults import FaultConfig


@pytest.mark.parametrize(
    ("link", "seed", "faults"),
    [("can", 0, ""), ("can", 2, "drop=0.05,corrupt=0.05,stuck=0.01/4"), ("serial", 1, ""),
     ("serial", 3, "drop=0.05,corrupt=0.05,duplicate=0.05,garbage=@40+10")],
)  # fmt: skip
def test_a_sil_trial_commands_what_the_model_commands_tick_by_tick(link: str, seed: int, faults: str) -> None:
    spec = TrialSpec("free", 50, seed, link, step_limit=700, faults=FaultConfig.parse(faults, seed))
    model = run_lockstep(spec, TablePolicy())
    firmware = run_lockstep(replace(spec, firmware="host"), TablePolicy())
    assert firmware["_commands"] == model["_commands"] and len(model["_commands"]) > 100
    assert firmware["reached_goal"] == model["reached_goal"]
    assert firmware["controller"]["link_rejected"] == model["controller"]["link_rejected"]


@pytest.mark.parametrize("link", ["can", "serial"])
def test_a_sil_trial_with_the_pqlf_kernel_commands_what_the_model_commands(link: str, pqlf_kernel_export: Path) -> None:
    """The bench's C step built with the PQLF Q-network's kernel ≡ the Python controller's fixed policy, with faults."""
    from controller.policies import make_policy

    policy = make_policy("fixed", pqlf_kernel_export)
    faults = FaultConfig.parse("drop=0.05,corrupt=0.05,stuck=0.01/4", 1)
    spec = TrialSpec("random", 100, 1, link, step_limit=700, faults=faults, model_dir=pqlf_kernel_export)
    model = run_lockstep(spec, policy)
    firmware = run_lockstep(replace(spec, firmware="host"), policy)
    assert firmware["_commands"] == model["_commands"] and len(model["_commands"]) > 100
    assert firmware["reached_goal"] == model["reached_goal"]
    assert firmware["_commands"] != run_lockstep(spec, TablePolicy())["_commands"]  # the kernel decided


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=180, check=False)


def test_the_controller_cli_runs_the_c_step(library: Path, tmp_path: Path) -> None:
    base = ("-m", "controller", "--link", "can:virtual:sil", "--goal", "5,3", "--policy", "table", "--firmware", "host")
    done = _run(*base, "--firmware-lib", str(library), "--ticks", "5", "--period-ms", "10")
    assert done.returncode == 0, done.stderr
    assert '"sonar": 5' in done.stdout  # nothing on the bus: the C step stopped every tick, for the sonars
    missing = _run(*base, "--firmware-lib", str(tmp_path / "none.so"), "--ticks", "1")
    assert missing.returncode == 2 and "make sil-lib" in missing.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("-m", "controller", "--link", "serial:maxbotix?left=loop://&front=loop://&right=loop://&cmd=loop://",
          "--goal", "1,1", "--policy", "table", "--firmware", "host"), "not MaxBotix ASCII"),
        (("-m", "hil", "--link", "mavlink", "--firmware", "host", "--trials", "1"), "--link can or serial"),
        (("-m", "hil", "--link", "serial", "--firmware", "qemu-m4", "--policy", "mlp", "--trials", "1"),
         "the table or the fixed policy"),
        (("-m", "hil", "--link", "serial", "--firmware", "qemu-m0", "--policy", "mlp", "--trials", "1"),
         "--firmware qemu-m0 runs the table or the fixed policy"),
        (("-m", "hil", "--link", "mavlink", "--firmware", "qemu-m0", "--trials", "1"), "--link can or serial"),
    ],
)  # fmt: skip
def test_firmware_host_elsewhere_is_a_clear_usage_error(args: tuple[str, ...], message: str) -> None:
    done = _run(*args)
    assert done.returncode == 2 and message in done.stderr


def test_the_sil_controller_is_the_c_step(tmp_path: Path) -> None:
    """The bench really built the C step (not the Python one) for --firmware host."""
    from controller.links.can_link import CanLink
    from controller.loop import ControllerConfig
    from hil.firmware.step import make_controller

    link = CanLink.open(channel="sil-kind")
    try:
        controller = make_controller("host", link, TablePolicy(), ControllerConfig(goal_ne=(1.0, 1.0)))
        assert isinstance(controller, FirmwareController)
        controller.tick(0)
        assert controller.firmware.state.rx_ticks == 1
    finally:
        link.close()


def test_the_fixed_policy_needs_a_library_with_the_kernel(library: Path, kernel_export: Path, tmp_path: Path) -> None:
    from controller.firmware import make_controller
    from controller.links.can_link import CanLink
    from controller.loop import ControllerConfig
    from controller.policies import make_policy
    from export.controller_sil import build_library

    policy, config = make_policy("fixed", kernel_export), ControllerConfig(goal_ne=(1.0, 1.0))
    link = CanLink.open(channel="sil-kernel")
    try:
        with pytest.raises(ValueError, match="without the kernel"):
            make_controller("host", link, policy, config, library=library)
        with_kernel = build_library(tmp_path / "k", kernel_artifacts=kernel_export)
        assert isinstance(make_controller("host", link, policy, config, library=with_kernel), FirmwareController)
    finally:
        link.close()


def test_the_step_runs_only_the_kernel_of_the_policys_model(
    kernel_export: Path, pqlf_kernel_export: Path, tmp_path: Path
) -> None:
    """A library with the perceptron's kernel refuses the PQLF policy; one with the PQLF kernel runs it."""
    from controller.firmware import make_controller
    from controller.links.can_link import CanLink
    from controller.loop import ControllerConfig
    from controller.policies import make_policy
    from export.controller_sil import build_library

    policy, config = make_policy("fixed", pqlf_kernel_export), ControllerConfig(goal_ne=(1.0, 1.0))
    link = CanLink.open(channel="sil-pqlf-kernel")
    try:
        perceptron_kernel = build_library(tmp_path / "perceptron", kernel_artifacts=kernel_export)
        with pytest.raises(ValueError, match="runs the kernel of model"):
            make_controller("host", link, policy, config, library=perceptron_kernel)
        pqlf_kernel = build_library(tmp_path / "pqlf", kernel_artifacts=pqlf_kernel_export)
        controller = make_controller("host", link, policy, config, library=pqlf_kernel)
        assert isinstance(controller, FirmwareController)
        assert controller.firmware.kernel_model == policy.model.model_sha256 != ""
    finally:
        link.close()
