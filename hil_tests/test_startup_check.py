"""The nodes run `ppc check` at start-up: they refuse a config that fails it, or warn (option)."""

from __future__ import annotations

import logging

import pytest

from ppc_embedded import load_config
from ppc_embedded.cli import main
from tests.conftest import CONFIG


@pytest.fixture
def too_slow(tmp_path):
    """The paper's PF gains at 100 Hz: `ppc check` says no (the loops need kHz)."""
    path = tmp_path / "pf_100hz.yaml"
    text = (CONFIG / "paper_pf.yaml").read_text().replace("rate_hz: 5000", "rate_hz: 100")
    path.write_text(text)
    assert load_config(path).rate_hz == 100
    return path


def test_can_node_refuses_a_config_that_fails_the_check(too_slow, caplog):
    with caplog.at_level(logging.ERROR):
        code = main(
            [
                "node",
                "can",
                "--config",
                str(too_slow),
                "--vehicle",
                "1",
                "--interface",
                "virtual",
                "--channel",
                "ppc-check-refuse",
            ]
        )
    assert code == 3
    assert "refusing to start" in caplog.text and "needs about" in caplog.text


def test_can_node_warns_and_runs_with_check_warn(too_slow, caplog):
    with caplog.at_level(logging.WARNING):
        code = main(
            [
                "node",
                "can",
                "--config",
                str(too_slow),
                "--vehicle",
                "1",
                "--interface",
                "virtual",
                "--channel",
                "ppc-check-warn",
                "--check",
                "warn",
                "--duration",
                "0.3",
            ]
        )
    assert code == 0
    assert "starting anyway" in caplog.text


def test_mavlink_node_refuses_a_config_that_fails_the_check(tmp_path, caplog):
    path = tmp_path / "robots_10hz.yaml"
    path.write_text((CONFIG / "ir_robots.yaml").read_text().replace("rate_hz: 50", "rate_hz: 10"))
    with caplog.at_level(logging.ERROR):
        code = main(
            [
                "node",
                "mavlink",
                "--config",
                str(path),
                "--vehicle",
                "1",
                "--url",
                "udpout:127.0.0.1:9",
            ]
        )
    assert code == 3 and "refusing to start" in caplog.text


def test_tuned_configs_pass_the_startup_check():
    from bridges.runtime import startup_check

    for name in ("paper_pf_100hz.yaml", "ir_robots_50hz.yaml"):
        assert startup_check(load_config(CONFIG / name))
