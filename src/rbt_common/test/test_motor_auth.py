"""rbt_common.motor_auth: the motor obeys the controller's session alone (every refusal path)."""

from __future__ import annotations

import hashlib
import hmac
import os
from dataclasses import replace
from pathlib import Path

import pytest
from rbt_common.errors import ConfigError
from rbt_common.motor_auth import Kind, MotorGate, MotorSigner, SignedCommand, read_key, sign, write_key

MS = 1_000_000
TIMEOUT_S = 0.5
KEY = bytes(range(32))


def _gate(key: bytes | None = KEY) -> MotorGate:
    return MotorGate(key, TIMEOUT_S)


def test_signature_is_hmac_sha256_of_the_documented_text() -> None:
    # the documented message text, HMAC'd independently with hashlib
    want = hmac.new(KEY, b"rbt-motor|command|abc|7|1", hashlib.sha256).hexdigest()
    assert sign(KEY, Kind.COMMAND, "abc", 7, True) == want
    assert sign(KEY, Kind.HEARTBEAT, "abc", 7, True) != want  # a heartbeat is not a command


def test_the_controller_switches_the_motor_and_its_heartbeat_keeps_it_on() -> None:
    g, c = _gate(), MotorSigner(KEY)
    assert g.motor_on(0) == (False, "no controller session yet")
    assert g.offer(c.next(Kind.COMMAND, True), 0)[0]
    assert g.motor_on(10 * MS)[0]
    for k in range(1, 20):  # heartbeats every 100 ms keep it alive well past the 0.5 s timeout
        assert g.offer(c.next(Kind.HEARTBEAT, True), k * 100 * MS)[0]
    assert g.motor_on(1950 * MS)[0]
    assert g.offer(c.next(Kind.COMMAND, False), 2000 * MS)[0]
    assert g.motor_on(2001 * MS) == (False, f"controller session {c.session[:8]} commands off")


def test_a_lost_heartbeat_stops_the_motor_after_the_timeout() -> None:
    g, c = _gate(), MotorSigner(KEY)
    g.offer(c.next(Kind.COMMAND, True), 0)
    assert g.motor_on(500 * MS)[0]  # exactly the timeout: still alive
    on, why = g.motor_on(501 * MS)
    assert not on and "heartbeat lost" in why


def test_only_commands_switch_the_motor_a_heartbeat_keeps_the_session_alive() -> None:
    g, c = _gate(), MotorSigner(KEY)
    g.offer(c.next(Kind.COMMAND, False), 0)
    assert g.offer(c.next(Kind.HEARTBEAT, True), MS)[0]  # accepted (liveness) ...
    assert not g.motor_on(2 * MS)[0]  # ... but only a command switches on
    stale = c.next(Kind.HEARTBEAT, False)  # sent just before the "on" command, delivered after it
    g.offer(c.next(Kind.COMMAND, True), 3 * MS)
    assert g.offer(stale, 4 * MS)[0]
    assert g.motor_on(5 * MS)[0]


@pytest.mark.parametrize("key", [KEY, None])
def test_foreign_commands_are_refused(key: bytes | None) -> None:
    g, c = _gate(key), MotorSigner(key)
    g.offer(c.next(Kind.COMMAND, False), 0)
    # a tool publishing enable=true without a session (ros2 topic pub)
    ok, why = g.offer(SignedCommand(Kind.COMMAND, "", 0, True), MS)
    assert not ok and "no controller session" in why
    # a second controller (its own session, even with the cell's key) while the first is alive
    other = MotorSigner(key)
    ok, why = g.offer(other.next(Kind.COMMAND, True), 2 * MS)
    assert not ok and f"session {c.session[:8]} holds the motor" in why
    assert not g.motor_on(3 * MS)[0]
    assert g.state.refused == 2 and g.state.last_refusal == why


def test_a_wrong_or_missing_signature_is_refused_and_a_replay_too() -> None:
    g, c = _gate(), MotorSigner(KEY)
    on = c.next(Kind.COMMAND, True)
    assert not g.offer(replace(on, auth=""), 0)[0]  # unsigned
    forged = MotorSigner(b"another key of 32 bytes.........", session=c.session).next(Kind.COMMAND, True)
    ok, why = g.offer(forged, MS)
    assert not ok and "not signed with the cell's session key" in why
    assert g.offer(on, 2 * MS)[0]
    off = c.next(Kind.COMMAND, False)
    assert g.offer(off, 3 * MS)[0]
    ok, why = g.offer(on, 4 * MS)  # the recorded "on" replayed
    assert not ok and "a replay" in why
    assert not g.motor_on(5 * MS)[0]


def test_a_new_session_takes_over_only_from_a_silent_one_and_an_old_one_never_returns() -> None:
    g, first = _gate(), MotorSigner(KEY)
    old_on = first.next(Kind.COMMAND, True)
    g.offer(old_on, 0)
    second = MotorSigner(KEY)  # the driver restarted
    assert not g.offer(second.next(Kind.COMMAND, False), 400 * MS)[0]  # the first is still alive
    assert g.offer(second.next(Kind.COMMAND, False), 501 * MS)[0]  # silent > 0.5 s: takes over
    assert g.state.session == second.session and not g.motor_on(502 * MS)[0]
    # the first session's messages (a replayed bag of the earlier run) never come back
    g2 = MotorGate(KEY, TIMEOUT_S)
    g2.state = g.state
    ok, why = g2.offer(first.next(Kind.COMMAND, True), 2000 * MS)
    assert not ok and "held the motor before" in why


def test_the_estop_overrides_the_controller() -> None:
    g, c = _gate(), MotorSigner(KEY)
    g.offer(c.next(Kind.COMMAND, True), 0)
    g.set_estop(True)
    assert g.motor_on(MS) == (False, "e-stop pressed")
    g.set_estop(False)
    assert g.motor_on(2 * MS)[0]


def test_key_files(tmp_path: Path) -> None:
    p = tmp_path / "motor.key"
    key = write_key(p)
    assert len(key) == 32 and oct(p.stat().st_mode & 0o777) == "0o600"
    assert read_key(p) == key
    os.chmod(p, 0o644)
    with pytest.raises(ConfigError, match="readable by others"):
        read_key(p)
    os.chmod(p, 0o600)
    p.write_text("00ff\n")
    with pytest.raises(ConfigError, match="at least 16 needed"):
        read_key(p)
    p.write_text("not hex\n")
    with pytest.raises(ConfigError, match="not a hex key"):
        read_key(p)
    with pytest.raises(ConfigError, match="cannot read"):
        read_key(tmp_path / "missing.key")
