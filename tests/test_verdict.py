"""Verdict records: written by `ppc campaign` (certificates) and `ppc check` (quick checks),
verified by a node at start-up (pure Python)."""

from __future__ import annotations

import json
import shutil

import pytest

from ppc_embedded import load_config
from ppc_embedded.verdict import config_digest, record_path, verify_verdict, write_verdict
from tests.conftest import CONFIG

SHIPPED = sorted(CONFIG.glob("*.yaml"))


@pytest.fixture
def robots_copy(tmp_path):
    path = tmp_path / "robots.yaml"
    shutil.copy(CONFIG / "ir_robots_50hz.yaml", path)
    return path


def write_ok(config):
    return write_verdict(
        config, ok=True, rate_hz=config.rate_hz, margins=[0.2], seeds=[1], evidence="test"
    )


def test_record_lives_beside_the_yaml(tmp_path):
    assert record_path(tmp_path / "a.yaml") == tmp_path / "a.verdict.json"
    assert record_path("x/b.yml") == record_path("x/b.yaml")


def test_an_ok_record_lets_exactly_that_config_start(robots_copy):
    config = load_config(robots_copy)
    assert not verify_verdict(config).ok  # no record yet
    assert "ppc check" in verify_verdict(config).message
    assert write_ok(config) == robots_copy.with_name("robots.verdict.json")
    verdict = verify_verdict(config)
    assert verdict.ok, verdict.message


def test_comments_do_not_matter_but_any_value_does(robots_copy):
    write_ok(load_config(robots_copy))
    robots_copy.write_text("# a comment\n" + robots_copy.read_text())
    assert verify_verdict(load_config(robots_copy)).ok
    robots_copy.write_text(robots_copy.read_text().replace("kp:", "kp:  ", 1))
    assert verify_verdict(load_config(robots_copy)).ok  # layout only
    changed = load_config(robots_copy).replace("limits", output=0.4)
    assert config_digest(changed) != config_digest(load_config(robots_copy))
    verdict = verify_verdict(changed)
    assert not verdict.ok and "changed" in verdict.message


def test_a_record_at_another_rate_is_refused(robots_copy):
    config = load_config(robots_copy)
    write_ok(config.replace(rate_hz=100.0))
    verdict = verify_verdict(config)
    assert not verdict.ok and "100.0 Hz" in verdict.message and "50 Hz" in verdict.message


def test_a_no_record_is_refused(robots_copy):
    config = load_config(robots_copy)
    write_verdict(config, ok=False, rate_hz=50, margins=[-0.1], seeds=[1], evidence="ppc check")
    verdict = verify_verdict(config)
    assert not verdict.ok and "NO" in verdict.message


def test_another_library_version_is_refused(robots_copy):
    config = load_config(robots_copy)
    path = write_ok(config)
    record = json.loads(path.read_text())
    path.write_text(json.dumps({**record, "library": "0.0.1"}))
    verdict = verify_verdict(config)
    assert not verdict.ok and "0.0.1" in verdict.message


@pytest.mark.parametrize("text", ["", "{", "[1, 2]", '{"rate_hz": "fast"}', "\xff"])
def test_a_malformed_record_is_refused_not_a_crash(robots_copy, text):
    config = load_config(robots_copy)
    record_path(robots_copy).write_bytes(text.encode("latin-1"))
    assert not verify_verdict(config).ok


def test_margins_that_are_not_finite_are_stored_as_null(robots_copy):
    config = load_config(robots_copy)
    path = write_verdict(
        config, ok=False, rate_hz=50, margins=[float("nan")], seeds=[1], evidence="x"
    )
    assert json.loads(path.read_text())["margins"] == [None]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_config_carries_a_current_record(path):
    """`python3 tasks.py verdicts` rewrites them after a config or library change."""
    record = json.loads(record_path(path).read_text())
    assert record["digest"] == config_digest(load_config(path))
    verdict = verify_verdict(load_config(path))
    startable = record["ok"] and record.get("purpose", "vehicle") == "vehicle"
    assert verdict.ok == startable, verdict.message


def campaign_record(config, verdict="OK", purpose="vehicle"):
    entry = {"file": "c.yaml", "runs": 300, "verdict": verdict, "summary": "c.yaml: ..."}
    return write_verdict(
        config,
        ok=verdict == "OK",
        verdict=verdict,
        rate_hz=config.rate_hz,
        margins=[0.3],
        seeds=[],
        evidence=f"ppc campaign: c.yaml {verdict}",
        kind="campaign",
        purpose=purpose,
        campaigns=[entry],
    )


def test_a_quick_check_never_replaces_the_campaign_certificate(robots_copy):
    from ppc_embedded.verdict import CertificateKept

    config = load_config(robots_copy)
    campaign_record(config, "NO")
    with pytest.raises(CertificateKept, match="campaign certificate"):
        write_ok(config)  # `ppc check`'s three seeds would have said OK
    assert "NO" in verify_verdict(config).message
    robots_copy.write_text(robots_copy.read_text().replace("output: 0.5", "output: 0.4"))
    changed = load_config(robots_copy)  # another config: its check replaces the stale record
    assert changed.raw != config.raw
    write_ok(changed)
    assert verify_verdict(changed).ok


def test_campaign_records_say_ok_no_or_not_enough_runs(robots_copy):
    config = load_config(robots_copy)
    campaign_record(config, "OK")
    verdict = verify_verdict(config, require_campaign=True)
    assert verdict.ok and "ppc campaign" in verdict.message
    campaign_record(config, "INSUFFICIENT")
    verdict = verify_verdict(config)
    assert not verdict.ok and "not enough runs" in verdict.message
    record = json.loads(record_path(robots_copy).read_text())
    assert (record["format"], record["kind"], record["ok"]) == (2, "campaign", False)
    assert record["campaigns"][0]["runs"] == 300


def test_a_research_config_is_refused_whatever_its_verdict(robots_copy):
    config = load_config(robots_copy)
    campaign_record(config, "OK", purpose="research")
    verdict = verify_verdict(config)
    assert not verdict.ok and "research config" in verdict.message


def test_a_check_record_passes_but_says_it_is_no_certificate(robots_copy):
    config = load_config(robots_copy)
    write_ok(config)
    verdict = verify_verdict(config)
    assert verdict.ok and "no campaign certificate" in verdict.message
    assert not verify_verdict(config, require_campaign=True).ok
    record = json.loads(record_path(robots_copy).read_text())
    del record["kind"], record["purpose"], record["verdict"]  # a format-1 record
    record_path(robots_copy).write_text(json.dumps({**record, "format": 1}))
    assert verify_verdict(config).ok


def test_bad_record_fields_are_refused_at_writing(robots_copy):
    config = load_config(robots_copy)
    for bad in ({"kind": "seeds"}, {"purpose": "demo"}, {"verdict": "MAYBE"}):
        with pytest.raises(ValueError):
            write_verdict(config, ok=True, rate_hz=50, margins=[], seeds=[], evidence="x", **bad)
