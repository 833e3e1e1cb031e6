"""Chain YAML configuration: validation, defaults, line-aware errors."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest
from pydantic import ValidationError

from pneutrunk.cascade.config import (
    ChainConfig,
    config_from_argument,
    default_config,
    load_config,
    parse_config,
)
from pneutrunk.cascade.errors import ConfigError
from pneutrunk.modules.calibration.feedforward import default_model_path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_default_config_is_three_pneutrunk_modules_with_default_models():
    cfg = default_config()
    assert cfg.module_total == 3
    assert {m.profile for m in cfg.modules} == {"pneutrunk"}
    assert {m.feedforward for m in cfg.modules} == {"default"}
    assert config_from_argument("default") == cfg


@pytest.mark.parametrize("name, count", [("chain_1.yaml", 1), ("chain_3.yaml", 3),
                                         ("chain_6.yaml", 6)])
def test_examples_load(name, count):
    cfg = load_config(EXAMPLES / name)
    assert cfg.module_total == count
    assert cfg.source == str(EXAMPLES / name)


def test_module_list_entries_override_defaults():
    cfg = load_config(EXAMPLES / "chain_6.yaml")
    assert [m.stiffness_bar for m in cfg.modules] == [10.5, 10.0, 9.5, 9.0, 9.0, 9.0]
    assert cfg.modules[5].tilt_limits_x_deg == (-8.0, 8.0)
    assert cfg.modules[0].tilt_limits_x_deg is None
    assert cfg.payload.mass_kg == pytest.approx(0.3)
    assert cfg.tool_offset_m == pytest.approx((0.0, 0.0, 0.04))


def test_payload_is_parsed():
    cfg = parse_config("name: c\nmodule_count: 2\n"
                       "payload: {mass_kg: 0.3, offset_m: [0.0, 0.0, 0.02]}\n")
    assert cfg.payload.mass_kg == pytest.approx(0.3)
    assert cfg.payload.offset_m == pytest.approx((0.0, 0.0, 0.02))


def test_module_count_copies_defaults():
    cfg = parse_config("name: c\nmodule_count: 4\nmodule_defaults: {stiffness_bar: 7.5}\n")
    assert [m.stiffness_bar for m in cfg.modules] == [7.5] * 4


def test_model_file_resolves_relative_to_the_yaml_file(tmp_path, monkeypatch):
    (tmp_path / "models").mkdir()
    shutil.copy(default_model_path("pneutrunk"), tmp_path / "models" / "ff.json")
    path = tmp_path / "chain.yaml"
    path.write_text("name: c\nmodules:\n  - feedforward: models/ff.json\n  - {}\n")
    monkeypatch.chdir(tmp_path.parent)
    cfg = load_config(path)
    assert Path(cfg.modules[0].feedforward) == (tmp_path / "models" / "ff.json").resolve()
    assert cfg.modules[1].feedforward == "default"


def test_config_is_frozen():
    cfg = default_config()
    with pytest.raises(ValidationError):
        cfg.name = "other"


# Each case: YAML text, the line and the field path the error must name, a word of the reason.
ERRORS = {
    "missing field": ("module_count: 2\nrates: {task_rate_hz: 10}\n", 1, "name", "missing"),
    "unknown field": ("name: c\nmodule_count: 2\nrats: {}\n", 3, "rats", "unknown"),
    "nested unknown": ("name: c\nmodule_count: 2\nmodule_defaults:\n  stifness_bar: 3\n", 4,
                       "module_defaults.stifness_bar", "unknown"),
    "wrong type": ("name: c\nmodule_count: 2\nrates:\n  task_rate_hz: fast\n", 4,
                   "rates.task_rate_hz", "number"),
    "bool for a number": ("name: c\nmodule_count: 2\ntool_offset_m: [0, 0, true]\n", 3,
                          "tool_offset_m[2]", "number"),
    "negative count": ("name: c\nmodule_count: -2\n", 2, "module_count",
                       "greater than or equal to 1 (got -2)"),
    "list entry": ("name: c\nmodules:\n  - stiffness_bar: 9\n  - stiffness_bar: -1\n", 4,
                   "modules[1].stiffness_bar", "greater than 0"),
    "missing model file": ("name: c\nmodules:\n  - {}\n  - feedforward: nothere.json\n", 4,
                           "modules[1].feedforward", "does not exist"),
    "unknown profile": ("name: c\nmodule_count: 1\nmodule_defaults: {profile: nope}\n", 3,
                        "module_defaults.profile", "pneutrunk"),
    "count and list": ("name: c\nmodule_count: 2\nmodules: [{}, {}]\n", 3, "modules",
                       "exactly one"),
    "rates out of order": ("name: c\nmodule_count: 1\nrates:\n  task_rate_hz: 500\n", 3,
                           "rates", "task_rate_hz <= control_rate_hz"),
    "yaml syntax": ("name: c\nmodule_count: [1\n", 3, "", "invalid YAML"),
    "duplicate key": ("name: c\nmodule_count: 1\nname: d\n", 3, "name", "duplicate"),
}


@pytest.mark.parametrize("case", sorted(ERRORS))
def test_errors_name_file_line_and_field(case, tmp_path):
    text, line, field, reason = ERRORS[case]
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    err = info.value
    assert (err.file, err.line, err.field) == (str(path), line, field)
    assert reason in err.reason
    assert str(err).startswith(f"{path}:{line}: ")


def test_nonexistent_config_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "absent.yaml")


def test_programmatic_config_validates_too():
    with pytest.raises(ValidationError):
        ChainConfig(name="c", module_count=0)
    with pytest.raises(ValidationError):
        ChainConfig(name="c")


def test_twin_models_come_from_the_calibration(monkeypatch, tmp_path):
    """``twin`` calls ``pneutrunk.modules.calibration.regression.calibrate_twin_model`` once per
    profile, cached."""
    import types

    from pneutrunk.cascade.model import build_chain
    from pneutrunk.modules.calibration.feedforward import load_default_model

    calls = []

    def fake(profile, step_bar=0.2, cache_dir=None):
        calls.append((profile.name, step_bar, cache_dir))
        return load_default_model(profile.name)

    monkeypatch.setitem(sys.modules, "pneutrunk.modules.calibration.regression",
                        types.SimpleNamespace(calibrate_twin_model=fake))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    chain = build_chain(parse_config("name: c\nmodule_count: 3\n"
                                     "module_defaults: {feedforward: twin}\n"))
    assert calls == [("pneutrunk", 0.2, tmp_path / "pneutrunk-cascade" / "feedforward")]
    assert chain.module_count == 3
    (tmp_path / "c.yaml").write_text("name: c\nmodule_count: 1\ncalibration_cache_dir: ff\n"
                                     "module_defaults: {feedforward: twin}\n")
    build_chain(load_config(tmp_path / "c.yaml"))
    assert calls[-1][2] == tmp_path / "ff"


def test_twin_models_without_calibration_give_a_clear_error(monkeypatch):
    from pneutrunk.cascade.model import FeedForwardUnavailableError, build_chain

    monkeypatch.setitem(sys.modules, "pneutrunk.modules.calibration.regression", None)
    with pytest.raises(FeedForwardUnavailableError, match="'default' or a model file"):
        build_chain(parse_config("name: c\nmodule_count: 1\n"
                                 "module_defaults: {feedforward: twin}\n"))


# -- adapters (issue 14) -------------------------------------------------------------------------
def test_adapter_sim_keeps_its_old_spelling() -> None:
    from pneutrunk.cascade.config import SimAdapterConfig

    config = parse_config("name: a\nmodule_count: 2\nmodule_defaults: {adapter: sim}\n")
    assert all(isinstance(m.adapter, SimAdapterConfig) for m in config.modules)


def test_a_chain_adapter_applies_to_every_module_unless_one_names_its_own() -> None:
    config = parse_config(
        "name: a\nadapter: {kind: udp, plc_address: 10.0.0.2, scale_per_bar: 100}\n"
        "modules:\n  - {}\n  - {adapter: {kind: udp, plc_address: 10.0.0.3, scale_per_bar: 10}}\n")
    assert [m.adapter.plc_address for m in config.modules] == ["10.0.0.2", "10.0.0.3"]


@pytest.mark.parametrize(("adapter", "line", "field", "reason"), [
    ("{kind: opcua, endpoint: 'opc.tcp://10.0.0.1:4840'}", 3, "adapter.security",
     "required field is missing"),
    ("{kind: opcua, endpoint: 'opc.tcp://10.0.0.1:4840', security: {policy: Basic256Sha256}}",
     3, "adapter.security", "needs 'certificate' and 'private_key'"),
    ("{kind: opcua, endpoint: 'http://10.0.0.1', security: none}", 3, "adapter.endpoint",
     "should match pattern"),
    ("{kind: opcua, endpoint: 'opc.tcp://10.0.0.1', security: none, nodes: {tilt_x_deg: "
     "'::PLC:alpha_x'}}", 3, "adapter.nodes", "tilt_x_deg '::PLC:alpha_x': layout 'arrays' needs"),
    ("{kind: udp, plc_address: 10.0.0.2}", 3, "adapter.scale_per_bar",
     "required field is missing"),
    ("{kind: udp, plc_address: 10.0.0.2, scale_per_bar: 100, plc_port: 70000}", 3,
     "adapter.plc_port", "less than or equal to 65535"),
    ("{kind: modbus}", 3, "adapter", "does not match any of the expected tags"),
])
def test_adapter_errors_name_the_field(adapter: str, line: int, field: str, reason: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(f"name: a\nmodule_count: 1\nadapter: {adapter}\n", "c.yaml")
    assert str(info.value).startswith(f"c.yaml:{line}: {field}: ")
    assert reason in str(info.value)
