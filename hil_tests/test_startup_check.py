"""The nodes verify `ppc check`'s verdict record at start-up: no OK record for exactly this config
and rate -> they refuse (default) or warn (option)."""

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
    assert "refusing to start" in caplog.text and "no verdict record" in caplog.text
    assert f"ppc check {too_slow}" in caplog.text  # the command that makes one


@pytest.mark.parametrize(
    ("name", "reason"),
    [
        ("large_pf_100hz.yaml", "the verdict is NO"),  # its road campaign collides at run 1
        ("ir_robots.yaml", "a research config"),  # the paper's robots: campaigns/certify.yaml
    ],
)
def test_can_node_refuses_a_no_or_research_config(caplog, name, reason):
    with caplog.at_level(logging.ERROR):
        code = main(
            [
                "node",
                "can",
                "--config",
                str(CONFIG / name),
                "--vehicle",
                "1",
                "--interface",
                "virtual",
                "--channel",
                "ppc-check-no",
            ]
        )
    assert code == 3 and reason in caplog.text


def test_check_simulate_runs_ppc_check_and_records_an_ok_verdict(tmp_path, caplog):
    from bridges.runtime import startup_check
    from ppc_embedded.verdict import record_path

    path = tmp_path / "robots.yaml"
    path.write_text((CONFIG / "ir_robots_50hz.yaml").read_text())
    config = load_config(path)
    assert not startup_check(config)
    with caplog.at_level(logging.INFO):
        assert startup_check(config, simulate=True)
    assert record_path(path).exists() and "recorded in" in caplog.text
    assert startup_check(config)  # from now on without simulating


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
    assert code == 3 and "refusing to start" in caplog.text and "verdict" in caplog.text


def test_the_startup_check_follows_the_shipped_certificates():
    """ir_robots_50hz.yaml's campaign certified it; paper_pf_100hz.yaml's lost its funnels in
    every run (issue 20: `ppc check`'s three seeds had said OK): the first starts, the second
    is refused."""
    from bridges.runtime import startup_check

    assert startup_check(load_config(CONFIG / "ir_robots_50hz.yaml"))
    assert not startup_check(load_config(CONFIG / "paper_pf_100hz.yaml"))
