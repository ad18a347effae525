"""``swarm run --secure``: per-run credentials and an access-control policy, with Zenoh's own mechanisms.

Every process gets its own X.509 certificate (the identity is its common name:
``orchestrator``, ``plant``, ``recorder``, ``robot-<i>``) signed by a CA made
for this run alone, and its own Zenoh configuration file: TLS links only, with
mutual authentication, and an access-control policy that every process applies
to what it *receives* (so a peer that edits its own configuration gains
nothing). Robot i may publish only robot i's keys, the plant only the states
and its own bookkeeping keys. Why TLS and not user/password: see
``docs/security.md``.

Everything lands in ``DIR/secrets/`` (0700), private keys and configurations
0600. The CA's private key is not kept: nobody can mint a credential for this
run after it started.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
READ = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query")


def identity_of(name: str) -> str:
    """The certificate identity of a process name (``agent-3`` -> ``robot-3``)."""
    return "robot-" + name.split("-", 1)[1] if name.startswith("agent-") else name


def access_policy(*, root: str, robots: int) -> dict:
    """The ``access_control`` section: default deny, one subject and one policy per identity.

    Each identity may subscribe and query anywhere under ``root``; what it may *send* is:

    - orchestrator: everything (it serves the specs and releases the fault holds);
    - plant: the states, progress, frames (also re-sent, as replies), holds, nudges and its own events and token;
    - recorder: its own events, its report (which ticks it lacks) and token;
    - robot-i: robot i's coupled and control messages, its events and its tokens.
    """
    r = root
    rules: dict[str, tuple[list[str], tuple[str, ...], list[str]]] = {
        "egress": (["egress"], ALL_MESSAGES, [f"{r}/**"]),  # deny-by-default applies to egress too
        "read": (["ingress"], READ, [f"{r}/**"]),
        "orchestrator": (["ingress"], ("put", "delete", "declare_queryable", "reply", "liveliness_token"), [f"{r}/**"]),
        "plant": (["ingress"], ("put", "delete"), [f"{r}/robot/*/state", f"{r}/progress", f"{r}/frame",
                                                   f"{r}/event/plant", f"{r}/hold", f"{r}/nudge"]),
        "plant-tokens": (["ingress"], ("liveliness_token", "reply"), [f"{r}/alive/plant"]),
        "plant-resend": (["ingress"], ("declare_queryable", "reply"), [f"{r}/resend"]),
        "recorder": (["ingress"], ("put", "delete"), [f"{r}/event/recorder", f"{r}/recording"]),
        "recorder-tokens": (["ingress"], ("liveliness_token", "reply"), [f"{r}/alive/recorder", f"{r}/recorded"]),
    }
    grants = {"orchestrator": ["orchestrator"], "plant": ["plant", "plant-tokens", "plant-resend"],
              "recorder": ["recorder", "recorder-tokens"]}
    for i in range(1, robots + 1):
        rules[f"robot-{i}"] = (["ingress"], ("put", "delete"),
                               [f"{r}/robot/{i}/coupled", f"{r}/robot/{i}/control", f"{r}/event/agent/{i}"])
        rules[f"robot-{i}-tokens"] = (["ingress"], ("liveliness_token", "reply"),
                                      [f"{r}/alive/agent/{i}", f"{r}/ready/agent/{i}", f"{r}/link/*/{i}"])
        grants[f"robot-{i}"] = [f"robot-{i}", f"robot-{i}-tokens"]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [{"id": k, "permission": "allow", "flows": flows, "messages": list(messages), "key_exprs": keys}
                  for k, (flows, messages, keys) in rules.items()],
        "subjects": [{"id": who, "cert_common_names": [who]} for who in grants],
        "policies": [{"id": f"policy-{who}", "subjects": [who], "rules": ["egress", "read", *own]}
                     for who, own in grants.items()],
    }


@dataclass(frozen=True, slots=True)
class Credentials:
    """One process's files: its certificate, key and Zenoh configuration."""

    identity: str
    cert: Path
    key: Path
    config: Path


class RunSecrets:
    """The CA and every process's credentials for one run, under ``directory``."""

    def __init__(self, directory: Path, *, root: str, robots: int) -> None:
        from cryptography.hazmat.primitives.asymmetric import ec

        self.directory = directory
        self.root, self.robots = root, robots
        if directory.exists():  # a run directory reused with --force: the old run's credentials go
            shutil.rmtree(directory)
        directory.mkdir(mode=0o700)
        self._ca_key = ec.generate_private_key(ec.SECP256R1())
        self._ca_cert = _certificate(subject="swarm-sync run CA", public_key=self._ca_key.public_key(),
                                     issuer_key=self._ca_key, issuer=None, addresses=(), ca=True)
        self.ca = directory / "ca.pem"
        _write(self.ca, _pem(self._ca_cert), mode=0o644)
        self.policy = access_policy(root=root, robots=robots)
        self.issued: dict[str, Credentials] = {}

    def issue(self, name: str, *, addresses: tuple[str, ...]) -> Credentials:
        """Credentials for process ``name`` listening on ``addresses`` (the certificate names them)."""
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ec

        identity = identity_of(name)
        key = ec.generate_private_key(ec.SECP256R1())
        cert = _certificate(subject=identity, public_key=key.public_key(), issuer_key=self._ca_key,
                            issuer=self._ca_cert, addresses=addresses, ca=False)
        cert_path, key_path = self.directory / f"{identity}.pem", self.directory / f"{identity}.key"
        _write(cert_path, _pem(cert), mode=0o644)
        _write(key_path, key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()), mode=0o600)
        config = self.directory / f"{identity}.json5"
        _write(config, json.dumps(zenoh_security_config(ca=self.ca, cert=cert_path, key=key_path,
                                                        policy=self.policy), indent=1).encode(), mode=0o600)
        creds = Credentials(identity=identity, cert=cert_path, key=key_path, config=config)
        self.issued[name] = creds
        return creds

    def forget_ca_key(self) -> None:
        """Once every process has its credentials: nothing else can be signed for this run."""
        self._ca_key = None


def zenoh_security_config(*, ca: Path, cert: Path, key: Path, policy: dict | None) -> dict:
    """The Zenoh configuration (a JSON5 document) one process loads with ``--config``."""
    doc: dict = {
        "transport": {"link": {
            "protocols": ["tls"],  # plain TCP is refused
            "tls": {"root_ca_certificate": str(ca),
                    "listen_certificate": str(cert), "listen_private_key": str(key),
                    "connect_certificate": str(cert), "connect_private_key": str(key),
                    "enable_mtls": True, "verify_name_on_connect": True},
        }},
    }
    if policy is not None:
        doc["access_control"] = policy
    return doc


def _certificate(*, subject: str, public_key, issuer_key, issuer, addresses: tuple[str, ...], ca: bool):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    builder = (x509.CertificateBuilder().subject_name(name)
               .issuer_name(issuer.subject if issuer is not None else name)
               .public_key(public_key).serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=7))
               .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                            data_encipherment=False, key_agreement=False, key_cert_sign=ca,
                                            crl_sign=ca, encipher_only=False, decipher_only=False), critical=True))
    if not ca:
        sans = [x509.IPAddress(ipaddress.ip_address(a)) for a in addresses] + [x509.DNSName("localhost")]
        builder = (builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                         ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
    return builder.sign(issuer_key, hashes.SHA256())


def _pem(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def _write(path: Path, data: bytes, *, mode: int) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
