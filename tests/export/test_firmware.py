"""Cortex-M4/M0 builds: flash and RAM budgets, and no soft-float in the Cortex-M0 image."""

from __future__ import annotations

import subprocess

import pytest

from controller.messages import Mode
from export.arm import CPUS, FLOAT_SYMBOL, arm_compile, arm_link, float_symbols

FLASH_BUDGET = 4096
RAM_BUDGET = 512


@pytest.mark.parametrize("cpu", CPUS)
def test_flash_and_ram_within_budget(default_export, cpu):
    sizes = default_export.manifest["firmware"]["cortex"][cpu]
    assert 0 < sizes["flash_bytes"] <= FLASH_BUDGET
    assert 0 < sizes["ram_bytes"] <= RAM_BUDGET
    # The figures add up: flash = kernel text + rodata + libgcc helpers; RAM = data + bss + stack.
    assert sizes["flash_bytes"] == (
        sizes["kernel_text_bytes"] + sizes["kernel_rodata_bytes"] + sum(sizes["libgcc_helpers"].values())
    )
    assert sizes["ram_bytes"] == sizes["kernel_data_bytes"] + sizes["kernel_bss_bytes"] + sizes["worst_stack_bytes"]
    # The model tables really are in there: 176 int16 weights + 24 int32 biases.
    assert sizes["kernel_rodata_bytes"] >= 2 * (16 * 3 + 8 * 16) + 4 * (16 + 8)
    # The stack covers the deepest entry point, which calls the other two.
    assert sizes["worst_stack_bytes"] == sizes["stack_bytes"]["pqlf_classify_cm"] > sizes["stack_bytes"]["pqlf_infer"]


def _nm(path):
    done = subprocess.run(["arm-none-eabi-nm", str(path)], capture_output=True, text=True, check=True)
    return [line.split()[-1] for line in done.stdout.splitlines() if line.strip()]


def test_no_floating_point_symbol_in_the_m0_image(default_export):
    for path in (
        default_export.firmware / "cortex-m0" / "pqlf_size.elf",
        default_export.firmware / "cortex-m0" / "pqlf_infer.o",
    ):
        names = _nm(path)
        assert names, path
        assert not [n for n in names if FLOAT_SYMBOL.match(n)], path
        assert not [n for n in names if n.startswith(("__aeabi_f", "__aeabi_d"))], path
    assert default_export.manifest["firmware"]["cortex"]["cortex-m0"]["float_symbols"] == []


def test_the_float_check_catches_soft_float(default_export, tmp_path):
    """A kernel that divides a float pulls __aeabi_fdiv on the M0: the check must see it."""
    src = tmp_path / "src"
    src.mkdir()
    for path in (default_export.firmware / "src").iterdir():
        if path.is_file():
            (src / path.name).write_bytes(path.read_bytes())
    (src / "floaty.c").write_text(
        "volatile float pqlf_f = 3.0f;\nint main(void) { pqlf_f = pqlf_f / 7.0f; return (int)pqlf_f; }\n"
    )
    objects = [arm_compile(src, tmp_path, "cortex-m0", name) for name in ("startup.c", "floaty.c")]
    elf = arm_link(src, objects, tmp_path / "floaty.elf", "cortex-m0")
    found = float_symbols(elf)
    assert "__aeabi_fdiv" in found


def test_m4_and_m0_objects_exist_and_are_thumb(default_export):
    for cpu in CPUS:
        obj = default_export.firmware / cpu / "pqlf_infer.o"
        header = subprocess.run(
            ["arm-none-eabi-readelf", "-A", str(obj)], capture_output=True, text=True, check=True
        ).stdout
        assert ("v7E-M" if cpu == "cortex-m4" else "v6S-M") in header
        assert "THUMB" in header.upper()


def test_every_host_build_is_strict_and_the_ctypes_library_loads(tmp_path):
    """export.host_c is the one host gcc driver: a warning fails any build; a shared build loads in ctypes."""
    import ctypes

    from controller.errors import ExportError
    from export.host_c import compile_host

    (tmp_path / "warn.c").write_text("int f(int x) { int unused; return x; }\n")
    with pytest.raises(ExportError, match="unused"):
        compile_host([tmp_path / "warn.c"], tmp_path / "warn.so", shared=True)
    (tmp_path / "ok.c").write_text("int twice(int x) { return 2 * x; }\n")
    library = ctypes.CDLL(str(compile_host([tmp_path / "ok.c"], tmp_path / "libok.so", shared=True)))
    assert library.twice(21) == 42


# --- the whole controller (step + kernel + model + state): export.controller_cost -----------------------


@pytest.mark.parametrize("cpu", CPUS)
def test_whole_controller_sizes_are_in_the_manifest_and_add_up(default_export, cpu):
    controller = default_export.manifest["firmware"]["controller"]
    sizes, kernel = controller["cortex"][cpu], default_export.manifest["firmware"]["cortex"][cpu]
    image = sizes["image"]
    assert sizes["flash_bytes"] == image["text"] + image["rodata"] + image["data"]
    assert sizes["flash_bytes"] > kernel["flash_bytes"] + 2048  # the step is in there, not only the kernel
    assert sizes["state_bytes"] >= 400  # one pqlf_state
    assert sizes["ram_bytes"] == sizes["state_bytes"] + sizes["worst_stack_bytes"]
    # The step calls the kernel: its stack is deeper than the kernel's own worst.
    assert sizes["worst_stack_bytes"] == sizes["stack_bytes"]["pqlf_step"] > kernel["worst_stack_bytes"]
    assert sizes["image_ram_bytes"] >= sizes["ram_bytes"]
    assert sizes["float_symbols"] == []
    assert (
        controller["targets"][f"{cpu} flash_bytes <= {8192 if cpu == 'cortex-m4' else 12288}"]["value"]
        == (sizes["flash_bytes"])
    )


def test_instructions_per_step_on_the_emulated_m4(default_export):
    instructions = default_export.manifest["firmware"]["controller"]["instructions"]
    kernel, table = instructions["ticks"], instructions["ticks_table_policy"]
    assert set(kernel) == set(table) == {"clear", "blocked", "stop"}
    assert kernel["blocked"]["class_id"] != 0 and kernel["clear"]["class_id"] == 0
    # STOP skips the policy; the kernel costs more than the table lookup on a tick that asks the policy.
    assert 100 < kernel["stop"]["instructions"] < table["blocked"]["instructions"] < kernel["blocked"]["instructions"]
    assert kernel["blocked"]["instructions"] < 20_000
    target = default_export.manifest["firmware"]["controller"]["targets"]["cortex-m4 blocked tick <= 4000 instructions"]
    assert target == {"value": kernel["blocked"]["instructions"], "met": kernel["blocked"]["instructions"] <= 4000}


def test_the_aes_cmac_figures_are_in_the_manifest_beside_the_controller(default_export):
    """What the secured links will add (export.cmac_build): the MAC's object and its instructions per message."""
    cmac = default_export.manifest["firmware"]["cmac"]
    controller = default_export.manifest["firmware"]["controller"]
    for cpu in CPUS:
        sizes = cmac["cortex"][cpu]
        assert sizes["flash_bytes"] == sizes["object"]["text"] + sizes["object"]["rodata"] + sizes["object"]["data"]
        assert 0 < sizes["flash_bytes"] < controller["cortex"][cpu]["flash_bytes"] / 3
        assert sizes["ram_bytes"] == 0 and sizes["undefined_symbols"] == [] and sizes["float_symbols"] == []
    ops = cmac["instructions"]
    assert ops["aes_block"] < ops["cmac_16"] < ops["cmac_64"] and "SysTick" in cmac["method"]


def test_a_tick_in_the_wrong_mode_is_refused():
    from controller.errors import ExportError
    from export.controller_cost import instructions

    measured = {"blocked": (1, Mode.AVOID)}
    rows = "".join(f"tick {kernel} {secured} {k} 100 {int(Mode.GOAL)} 0\n"
                   for kernel in (0, 1) for secured in (0, 1) for k in (0, 1))  # fmt: skip
    with pytest.raises(ExportError, match="mode"):
        instructions("cal 0 800 1000\n" + rows, measured)
    assert instructions("cal 0 800 1000\n" + rows.replace(" 2 0\n", " 1 3\n"), measured)["ticks"]["blocked"] == {
        "tick": 1,
        "instructions": 125,
        "class_id": 3,
    }


def test_make_firmware_builds_the_example_for_m0_and_m4_and_cantools_c(default_export):
    work = default_export.firmware / "controller"
    for cpu in CPUS:
        assert (work / f"example-{cpu}" / "pqlf_controller_example.o").is_file()
    assert (work / "cantools" / "libpqlf_dbc.so").is_file()


def test_the_m0s_instructions_and_both_cpus_stages_are_in_the_manifest(default_export):
    """Done when: clear, blocked and STOP on the M0 beside the M4's, each split into the step's stages."""
    controller = default_export.manifest["firmware"]["controller"]
    m4, m0 = controller["instructions"]["ticks"], controller["instructions_cortex_m0"]["ticks"]
    assert set(m4) == set(m0) == {"clear", "blocked", "stop"}
    assert "microbit" in controller["instructions_cortex_m0"]["method"]
    for name in m4:
        assert m0[name]["instructions"] > m4[name]["instructions"]  # Thumb-1, no divide
        for ticks in (m4, m0):
            stages = ticks[name]["stages"]
            assert list(stages) == ["frame_checks", "geometry", "policy", "executor", "output_frames"]
            assert ticks[name]["instructions"] - 10 <= sum(stages.values()) <= ticks[name]["instructions"] * 1.01 + 40
    assert m0["stop"]["stages"]["policy"] == 0 < m0["blocked"]["stages"]["policy"]
