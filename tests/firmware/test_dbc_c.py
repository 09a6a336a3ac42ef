"""The DBC as a first-class artefact: cantools' own C generator's output compiles with -Wall -Werror."""

from __future__ import annotations

from pathlib import Path

from controller.codecs import can_codec
from export.controller_codegen import config_header, dbc_sources, write_controller_sources
from export.controller_cost import compile_cantools_c


def test_cantools_generate_c_source_compiles_with_wall_werror(tmp_path: Path) -> None:
    """Fails on the DBC with the signal ``Case`` (cantools emits ``uint8_t case;``); ``make firmware`` runs it too."""
    assert compile_cantools_c(can_codec.DBC_PATH, tmp_path).is_file()


def test_cycle_times_and_the_no_measurement_value_name() -> None:
    database = can_codec.database()
    plain = (*can_codec.SENSOR_FRAMES, *can_codec.CONTROLLER_FRAMES)
    assert {m.name: m.cycle_time for m in database.messages} == dict.fromkeys(
        (*plain, *(name + can_codec.SECURED_SUFFIX for name in plain)), 100
    )
    sonar = database.get_message_by_name("SONAR_RANGES")
    assert all(sonar.get_signal_by_name(s).choices == {0xFFFF: "NO_MEASUREMENT"} for s in ("Left", "Front", "Right"))
    assert database.get_message_by_name("STEERING_CMD").get_signal_by_name("ClassId").choices[7] == "ALL_BLOCKED"


def test_generated_sources_are_deterministic_and_integer_only(tmp_path: Path) -> None:
    first, second = dbc_sources(), dbc_sources()
    assert first == second and "cantools version" in first[0] and " 20" not in first[0].split("\n", 8)[3]
    header = config_header()
    assert "PQLF_CONFIRM_FRAMES (10)" in header and "PQLF_PI_UNITS (31416)" in header
    written = write_controller_sources(tmp_path)
    step = (tmp_path / "pqlf_controller.c").read_text(encoding="utf-8")
    assert "float" not in step and "double" not in step and {p.name for p in written} >= {"pqlf_dbc.c"}
