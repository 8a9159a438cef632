"""Motor authority: the roller motor obeys the controller's session alone (ROS-free).

The mechanism (docs/driver.md, "Motor authority") has two halves:

* the controller (the driver) opens a **session** when it starts: a random session id. Every
  message it sends to the motor carries the session id, a sequence number and, when a session
  key is configured, an HMAC-SHA256 of (kind, session, sequence, enable) under that key
  (:class:`MotorSigner`). Two kinds: ``command`` (topic ``motor/command``, on every change) and
  ``heartbeat`` (topic ``motor/heartbeat``, every heartbeat period, carrying the commanded state);
  each kind counts its own sequence, so the two topics need not be delivered in order;
* whatever executes the motor (the simulated plant, the device node) runs a :class:`MotorGate`:
  a message is refused when it has no session, fails the HMAC (another key, or none), repeats or
  goes back in its sequence (a replay), comes from a session other than the one holding the
  authority while that one is alive (a second controller, a foreign tool), or from a session
  that held the authority before (a replay of an older run). The first authentic session takes
  the authority; a new one may take it only after the holder fell silent for the heartbeat
  timeout (the controller restarted). The motor is on only while the holder's last command is
  "on", its last message is younger than the heartbeat timeout and the e-stop is released.
  Only commands switch the motor (on or off); a heartbeat only keeps the session alive (the two
  topics are not delivered in order: a heartbeat sent just before a command may arrive after it).

Without a key (``open``) the session, sequence and heartbeat rules still hold, but a tool that
copies the session id from the topic can forge commands: for development only; the launched
cell (scripts/launch_cell.sh) always gives both sides a fresh key file.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import os
import secrets
import stat
from dataclasses import dataclass, replace
from pathlib import Path

from rbt_common.errors import ConfigError
from rbt_common.stamps import s_to_ns

__all__ = [
    "KEY_BYTES",
    "GateState",
    "Kind",
    "MotorGate",
    "MotorSigner",
    "SignedCommand",
    "new_session_id",
    "read_key",
    "sign",
    "write_key",
]

#: length of a generated session key [bytes] (256 bits, the HMAC-SHA256 block of security)
KEY_BYTES = 32
#: shortest key accepted from a file [bytes]
KEY_MIN_BYTES = 16
#: sessions that held the authority and may never take it again (bounded memory)
RETIRED_SESSIONS = 16


class Kind(enum.Enum):
    """What a signed motor message is (part of the signature: a heartbeat is not a command)."""

    COMMAND = "command"
    HEARTBEAT = "heartbeat"


def new_session_id() -> str:
    """A random controller session id (128 bits, hex)."""
    return secrets.token_hex(16)


def write_key(path: str | Path) -> bytes:
    """Create (or replace) a key file readable by its owner only; returns the key."""
    key = secrets.token_bytes(KEY_BYTES)
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, (key.hex() + "\n").encode())
    finally:
        os.close(fd)
    return key


def read_key(path: str | Path) -> bytes:
    """The session key of a key file (hex text, at least ``KEY_MIN_BYTES``; owner-only access)."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"motor_key_file = {str(p)!r}: cannot read the motor session key ({exc})") from exc
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"motor_key_file = {str(p)!r}: readable by others (mode {stat.S_IMODE(st.st_mode):o}); "
                          "the key must be the owner's only (chmod 600)")
    try:
        key = bytes.fromhex(text)
    except ValueError as exc:
        raise ConfigError(f"motor_key_file = {str(p)!r}: not a hex key") from exc
    if len(key) < KEY_MIN_BYTES:
        raise ConfigError(f"motor_key_file = {str(p)!r}: key of {len(key)} bytes, at least {KEY_MIN_BYTES} needed")
    return key


def sign(key: bytes, kind: Kind, session: str, sequence: int, enable: bool) -> str:
    """HMAC-SHA256 (hex) of one motor message."""
    text = f"rbt-motor|{kind.value}|{session}|{int(sequence)}|{int(bool(enable))}".encode()
    return hmac.new(key, text, hashlib.sha256).hexdigest()


@dataclass(frozen=True)
class SignedCommand:
    """The authority fields of one motor message (``auth`` '' when unsigned)."""

    kind: Kind
    session: str
    sequence: int
    enable: bool
    auth: str = ""


class MotorSigner:
    """Controller side: one session, a sequence counter per kind, optional key."""

    def __init__(self, key: bytes | None, session: str | None = None) -> None:
        self.key = key
        self.session = session or new_session_id()
        self._seq = {Kind.COMMAND: 0, Kind.HEARTBEAT: 0}

    def last_sequence(self, kind: Kind) -> int:
        """The sequence of the last message of ``kind`` signed (0: none yet)."""
        return self._seq[kind]

    def next(self, kind: Kind, enable: bool) -> SignedCommand:
        self._seq[kind] += 1
        seq = self._seq[kind]
        auth = sign(self.key, kind, self.session, seq, enable) if self.key is not None else ""
        return SignedCommand(kind, self.session, seq, bool(enable), auth)


@dataclass(frozen=True)
class GateState:
    """What the motor executor knows about the authority (immutable)."""

    session: str = ""  # the session holding the authority ('' = none yet)
    command_seq: int = 0  # its last accepted command sequence
    heartbeat_seq: int = 0  # its last accepted heartbeat sequence
    last_ns: int | None = None  # receive time of its last accepted message
    enable: bool = False  # its last accepted command
    estop: bool = False  # e-stop pressed (the executor's own input)
    retired: tuple[str, ...] = ()  # sessions that held the authority before
    refused: int = 0  # messages refused so far
    last_refusal: str = ""


class MotorGate:
    """Executor side: accepts or refuses motor messages and says whether the motor may run.

    ``key`` None = open (unauthenticated, see the module docstring). Times are the executor's
    own receive times [ns] on a monotonic clock.
    """

    def __init__(self, key: bytes | None, heartbeat_timeout_s: float) -> None:
        if not heartbeat_timeout_s > 0.0:
            raise ConfigError(f"motor_heartbeat_timeout_s = {heartbeat_timeout_s!r}: must be > 0 s")
        self.key = key
        self.timeout_ns = s_to_ns(heartbeat_timeout_s)
        self.state = GateState()

    @property
    def authenticated(self) -> bool:
        return self.key is not None

    def _alive(self, now_ns: int) -> bool:
        s = self.state
        return bool(s.session) and s.last_ns is not None and now_ns - s.last_ns <= self.timeout_ns

    def _refuse(self, why: str) -> tuple[bool, str]:
        self.state = replace(self.state, refused=self.state.refused + 1, last_refusal=why)
        return False, why

    def offer(self, cmd: SignedCommand, now_ns: int) -> tuple[bool, str]:
        """Take one message; returns (accepted, why)."""
        s = self.state
        what = f"{cmd.kind.value} {'on' if cmd.enable else 'off'} (session {cmd.session[:8] or '-'}, #{cmd.sequence})"
        if not cmd.session:
            return self._refuse(f"{what} refused: no controller session")
        if self.key is not None and not hmac.compare_digest(
                sign(self.key, cmd.kind, cmd.session, cmd.sequence, cmd.enable), cmd.auth):
            return self._refuse(f"{what} refused: not signed with the cell's session key")
        if cmd.session != s.session:
            if cmd.session in s.retired:
                return self._refuse(f"{what} refused: that session held the motor before (a replay)")
            if s.session and self._alive(now_ns):
                return self._refuse(f"{what} refused: session {s.session[:8]} holds the motor "
                                    "(another controller, a foreign tool or a replay)")
            retired = (*s.retired, s.session)[-RETIRED_SESSIONS:] if s.session else s.retired
            s = replace(s, session=cmd.session, command_seq=0, heartbeat_seq=0, enable=False, retired=retired)
        last = s.command_seq if cmd.kind is Kind.COMMAND else s.heartbeat_seq
        if cmd.sequence <= last:
            self.state = s
            return self._refuse(f"{what} refused: sequence not above {last} (a replay or a duplicate)")
        if cmd.kind is Kind.COMMAND:
            s = replace(s, command_seq=cmd.sequence, enable=cmd.enable)
        else:
            s = replace(s, heartbeat_seq=cmd.sequence)
        self.state = replace(s, last_ns=now_ns)
        return True, f"{what} accepted"

    def set_estop(self, pressed: bool) -> None:
        self.state = replace(self.state, estop=bool(pressed))

    def motor_on(self, now_ns: int) -> tuple[bool, str]:
        """(motor may run, why) at now_ns."""
        s = self.state
        if not s.session:
            return False, "no controller session yet"
        if s.estop:
            return False, "e-stop pressed"
        if not self._alive(now_ns):
            return False, (f"controller heartbeat lost (session {s.session[:8]} silent for more than "
                           f"{self.timeout_ns / 1e9:g} s)")
        if not s.enable:
            return False, f"controller session {s.session[:8]} commands off"
        return True, f"controller session {s.session[:8]} commands on"
