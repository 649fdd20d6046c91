"""The command keys (``core.command_auth``): the setpoint node's private key, and the public key the
DCS bridge, a DCS side and the twin check with.

A graph in one process may make a pair for the run (:func:`ephemeral_keys`: nothing outside the
process can check its commands then, which is all an in-process graph needs); a graph of several
processes, or a DCS that checks the whole command, takes them from files: ``boiler-ctrl keygen
--commands --out DIR`` writes ``DIR/command_key.pem`` (private, mode 600: it stays with the
controller) and ``DIR/command_key.pub.pem`` (for the bridge and the DCS).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from boiler_ctrl.core.errors import BoilerCtrlError, ConfigError
from boiler_ctrl.io.signing import generate_keys, load_private_key, load_public_key

COMMAND_KEY = "command_key"
HOW_TO_MAKE = (
    f"make a pair once with 'boiler-ctrl keygen --commands --out DIR' and pass --command-key DIR/{COMMAND_KEY}.pem"
)


@dataclass(frozen=True)
class CommandKeys:
    private: Ed25519PrivateKey
    public: Ed25519PublicKey
    private_path: Path | None = None  # None: made for this run
    public_path: Path | None = None

    @property
    def ephemeral(self) -> bool:
        return self.private_path is None


def ephemeral_keys() -> CommandKeys:
    key = Ed25519PrivateKey.generate()
    return CommandKeys(key, key.public_key())


def public_path_of(private_path: Path) -> Path:
    """``DIR/command_key.pub.pem`` beside ``DIR/command_key.pem`` (keygen's pair)."""
    name = private_path.name.removesuffix(".pem")
    return private_path.with_name(f"{name}.pub.pem")


def load_command_keys(private_path: Path) -> CommandKeys:
    """The private key and its public half, which must lie beside it (as keygen writes them) and
    belong to it. Raises ConfigError naming the file."""
    private_path = Path(private_path)
    try:
        private = load_private_key(private_path)
        public_path = public_path_of(private_path)
        public = load_public_key(public_path)
    except BoilerCtrlError as err:  # the PEM readers say RecordingError: here it is a command key
        raise ConfigError(f"command key: {err}; {HOW_TO_MAKE}") from err
    raw = serialization.Encoding.Raw, serialization.PublicFormat.Raw
    if private.public_key().public_bytes(*raw) != public.public_bytes(*raw):
        raise ConfigError(f"{public_path}: not the public half of {private_path}")
    return CommandKeys(private, public, private_path, public_path)


def load_verify_key(path: str | Path) -> Ed25519PublicKey:
    """A public command key (PEM). Raises ConfigError naming the file."""
    try:
        return load_public_key(path)
    except BoilerCtrlError as err:
        raise ConfigError(f"command verify key: {err}") from err


def make_command_keys(out: Path) -> tuple[Path, Path]:
    """A new pair in ``out`` (never over an existing one)."""
    return generate_keys(Path(out), COMMAND_KEY)
