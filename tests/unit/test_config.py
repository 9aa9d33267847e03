import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from common.config import ConfigError, from_table, load_system, parse_system, service_config
from common.transport import TransportConfig, TransportError, zenoh_config
from deploy.launch import default_system_path
from services.estimator.service import EstimatorConfig
from services.learner.service import LearnerConfig
from services.logger.service import LoggerConfig


@dataclass(frozen=True)
class Demo:
    rate_hz: float = 30.0
    """Hz"""
    count: int = 3
    name: str = "x"
    kind: Literal["a", "b"] = "a"
    endpoints: tuple[str, ...] = ()
    out: Path = Path("o")

    def validate(self):
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz: must be > 0, got {self.rate_hz}")


def test_from_table_coerces_and_freezes():
    d = from_table(Demo, {"rate_hz": 10, "count": 2, "kind": "b", "endpoints": ["tcp/a:1"], "out": "p"})
    assert d == Demo(10.0, 2, "x", "b", ("tcp/a:1",), Path("p"))
    with pytest.raises(Exception):
        d.rate_hz = 3  # frozen


@pytest.mark.parametrize(
    "table,fragment",
    [
        ({"rate": 1}, "rate: unknown field"),
        ({"rate_hz": "fast"}, "rate_hz: expected a number, got 'fast'"),
        ({"count": 1.5}, "count: expected an integer"),
        ({"count": True}, "count: expected an integer"),
        ({"kind": "c"}, "kind: expected one of ['a', 'b']"),
        ({"endpoints": "tcp/a:1"}, "endpoints: expected a list"),
        ({"rate_hz": -1}, "rate_hz: must be > 0"),
    ],
)
def test_bad_fields_are_named(table, fragment):
    with pytest.raises(ConfigError) as e:
        from_table(Demo, table, where="services.demo.config")
    assert fragment in str(e.value) and str(e.value).startswith("services.demo.config.")


def test_system_file_replicas_instances_and_service_config():
    sys_cfg = parse_system(
        {
            "system": {"name": "t", "duration_s": 3},
            "transport": {"namespace": "lab"},
            "router": {"listen": ["tcp/127.0.0.1:1"]},
            "services": {
                "simulator": {"replicas": 2, "instance_prefix": "sim"},
                "logger": {"instances": ["rec"], "config": {"rotate_mb": 5}},
            },
        }
    )
    assert sys_cfg.transport.namespace == "lab" and sys_cfg.duration_s == 3.0
    assert sys_cfg.service("simulator").instances == ("sim-0", "sim-1")
    assert service_config(LoggerConfig, sys_cfg, "logger").rotate_mb == 5.0
    with pytest.raises(ConfigError, match="services.logger.config.flush_ms"):
        service_config(LoggerConfig, parse_system({"services": {"logger": {"config": {"flush_ms": 0}}}}), "logger")
    with pytest.raises(ConfigError, match="services.x.replica: unknown field"):
        parse_system({"services": {"x": {"replica": 2}}})
    with pytest.raises(ConfigError, match="unknown table"):
        parse_system({"sytem": {}})


def test_embedded_system_files_load():
    s = load_system(default_system_path())
    assert {e.name for e in s.services} == {"logger", "simulator", "perception", "estimator", "learner"}  # the real system only
    for path in default_system_path().parent.glob("*.toml"):
        system = load_system(path)
        for entry in system.services:
            if entry.name == "logger":
                service_config(LoggerConfig, system, "logger")  # every blueprint section loads
            if entry.name == "estimator":
                service_config(EstimatorConfig, system, "estimator").validate()  # the model it names is shipped
            if entry.name == "learner":
                service_config(LearnerConfig, system, "learner").validate()


def test_bad_toml_is_one_clear_error(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[system\nname=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_system(p)


def test_transport_config_builds_zenoh_config_and_rejects_bad_entries():
    conf = zenoh_config(TransportConfig(connect=("tcp/127.0.0.1:7447",), cfg=("transport/shared_memory/enabled:false",)))
    js = conf.get_json("scouting/multicast/enabled")
    assert js == "false"
    assert conf.get_json("transport/link/tx/lease") == "1000"
    with pytest.raises(TransportError, match="KEY:VALUE"):
        zenoh_config(TransportConfig(cfg=("novalue",)))
    with pytest.raises(TransportError):
        zenoh_config(TransportConfig(cfg=("no/such/path:1",)))


def test_bad_config_on_the_command_line_exits_2_with_one_line(tmp_path):
    p = tmp_path / "sys.toml"
    p.write_text('[services.logger.config]\nflush_ms = "soon"\n')
    r = subprocess.run([sys.executable, "-m", "services.logger", "--config", str(p)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "services.logger.config.flush_ms" in lines[0] and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "services.logger", "--flush-ms", "0"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "flush_ms" in r.stderr and "Traceback" not in r.stderr


def test_replay_takes_the_common_transport_flags_and_fails_with_one_line(tmp_path):
    def replay(*args):
        return subprocess.run([sys.executable, "-m", "deploy.cli", "replay", *args], capture_output=True, text=True, timeout=60)

    r = replay(str(tmp_path / "missing.mcap"), "--mode", "client", "--connect", "tcp/127.0.0.1:1", "--namespace", "other")
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [f"valet replay: no such file: {tmp_path / 'missing.mcap'}"]
    (tmp_path / "x.mcap").write_bytes(b"")
    r = replay(str(tmp_path / "x.mcap"), "--mode", "client", "--connect", "tcp/127.0.0.1:1")  # no router there
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and lines[0].startswith("valet replay: cannot open zenoh session:")
    for content in (b"", b"garbage", b"\x89MCAP0\r\n" + bytes(20)):  # empty, not MCAP, cut after the magic
        (tmp_path / "x.mcap").write_bytes(content)
        r = replay(str(tmp_path / "x.mcap"), "--wait-s", "0")
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 1 and len(lines) == 1 and "is not a readable MCAP file" in lines[0], r.stderr
    r = replay(str(tmp_path / "x.mcap"), "--cfg", "no-colon")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == ["valet replay: --cfg expects KEY:VALUE, got 'no-colon'"]


def test_train_without_a_router_fails_with_one_line():
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "train", "--mode", "client", "--connect", "tcp/127.0.0.1:1"],
                       capture_output=True, text=True, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and lines[0].startswith("valet train: cannot open zenoh session:"), r.stderr


def test_a_fixed_length_tuple_field_is_read_element_by_element():
    from dataclasses import dataclass

    from common.config import ConfigError, from_table

    @dataclass(frozen=True)
    class Ranged:
        span: tuple[float, int] = (0.0, 1)

    assert from_table(Ranged, {"span": [2, 3]}).span == (2.0, 3)
    with pytest.raises(ConfigError, match=r"span\[1\]: expected an integer"):
        from_table(Ranged, {"span": [2.0, 3.5]})
    with pytest.raises(ConfigError, match="expected 2 values"):
        from_table(Ranged, {"span": [1.0]})
