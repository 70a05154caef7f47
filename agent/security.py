"""The secure profile: per-process credentials and the router's access-control rules.

Zenoh's own mechanisms do all the work (never a hand-made check): the router authenticates
every session with `transport.auth.usrpwd` against a dictionary file, and its `access_control`
section (default deny) says which user may put, subscribe, query, reply or declare liveliness
tokens on which key expressions, per direction (ingress: from that session into the router;
egress: from the router to that session). Every sample of a swarm passes through the router
(clients everywhere, see docs/architecture.md), so the rules hold for the whole swarm.

Principals, one user per process, generated from the scenario (`guardians` = swarm.n), all
under `mosquito/<swarm>/`:

- `agent-<i>`: publishes `cmd/<i>` and `status/<i>`; reads `pose/*/*`, `clock`, `param/*` and
  `event/run_end`; queries `pose/*/*` (the fetch); token `alive/agent/<i>`.
- `world` and `gs` (the pose sources): publish `pose/*/*`, `clock`, `event/*` (`gs` also
  `gs/**`); read `cmd/*` and the agents' tokens; serve the pose queryable; token
  `alive/world/0` or `alive/gs/0`.
- `operator` (`mosquito param`): publishes `param/*`; reads `status/*` and the agents' tokens.
- `recorder` and `viewer`: publish nothing; read everything of the swarm; their readiness token
  `alive/recorder/0` or `alive/viewer/0` is the one thing they declare.
- `launcher` (only when it joins an external router): publishes nothing; reads `status/*`,
  `event/*` and every token.

Every principal also receives the swarm's subscriber declarations (egress
`declare_subscriber` on `mosquito/<swarm>/**`): a Zenoh publisher sends only once it knows a
matching subscriber exists, so without them nothing flows (measured). They name key
expressions, never payloads.

Agents read `event/run_end` besides pose, clock and param keys: it is how a run tells them to
stop. The launcher's own router session is local to the router and is not filtered.

Files (`write_profile`): `dictionary.txt` (user:password per line, mode 0600, for the router),
`router.json5` (access control + dictionary + TLS listen certificate), and one
`<user>.json5` per principal (its user and password, the CA to trust for `tls/` endpoints;
mode 0600). Every process takes its file as `--zenoh-config`, so a vehicle needs only its own
file: `python -m agent --id 3 --zenoh-config agent-3.json5 --connect tls/HOST:7447`.
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
from dataclasses import dataclass
from pathlib import Path

from agent.errors import ConfigError
from agent.keys import Keys

#: messages of Zenoh's access_control rules (zenoh 1.x)
PUT = "put"
SUB = "declare_subscriber"
QUERY = "query"
REPLY = "reply"
QUERYABLE = "declare_queryable"
TOKEN = "liveliness_token"
LQUERY = "liveliness_query"
LSUB = "declare_liveliness_subscriber"

#: principals besides the agents
POSE_SOURCES = ("world", "gs")
READERS = ("recorder", "viewer")
OTHERS = (*POSE_SOURCES, "operator", *READERS, "launcher")


def agent_user(gid: int) -> str:
    return f"agent-{int(gid)}"


def users(guardians: int) -> list[str]:
    """Every principal of a swarm of `guardians` agents."""
    if guardians < 1:
        raise ConfigError(f"a secure profile needs at least one guardian, got {guardians}")
    return [agent_user(i) for i in range(guardians)] + list(OTHERS)


def _rule(rid: str, messages: list[str], flow: str, keys: list[str]) -> dict:
    return {"id": rid, "messages": messages, "flows": [flow], "permission": "allow",
            "key_exprs": keys}


def _grants(keys: Keys, user: str) -> list[tuple[list[str], str, list[str]]]:
    """(messages, flow, key expressions) allowed to `user`."""
    r = keys.root
    if user.startswith("agent-"):
        gid = int(user.split("-", 1)[1])
        reads = [keys.pose_all(), keys.clock(), keys.param_all(), keys.event("run_end")]
        return [
            ([PUT], "ingress", [keys.cmd(gid), keys.status(gid)]),
            ([SUB], "egress", [keys.all()]),
            ([SUB], "ingress", reads),
            ([PUT], "egress", reads),
            ([QUERY], "ingress", [keys.pose_all()]),
            ([QUERYABLE, REPLY], "egress", [f"{r}/pose/**"]),
            ([TOKEN], "ingress", [keys.alive("agent", gid)]),
        ]
    if user in POSE_SOURCES:
        out = [keys.pose_all(), keys.clock(), keys.event_all()]
        if user == "gs":
            out.append(keys.gs_all())
        return [
            ([PUT], "ingress", out),
            ([SUB], "egress", [keys.all()]),
            ([SUB], "ingress", [keys.cmd_all()]),
            ([PUT], "egress", [keys.cmd_all()]),
            ([QUERYABLE, REPLY], "ingress", [f"{r}/pose/**"]),
            ([QUERY], "egress", [f"{r}/pose/**"]),
            ([LSUB, LQUERY], "ingress", [keys.alive_role("agent")]),
            ([TOKEN, REPLY], "egress", [keys.alive_role("agent")]),
            ([TOKEN], "ingress", [keys.alive(user, 0)]),
        ]
    if user == "operator":
        return [
            ([PUT], "ingress", [keys.param_all()]),
            ([SUB], "egress", [keys.all()]),
            ([SUB], "ingress", [keys.status_all()]),
            ([PUT], "egress", [keys.status_all()]),
            ([LSUB, LQUERY], "ingress", [keys.alive_role("agent")]),
            ([TOKEN, REPLY], "egress", [keys.alive_role("agent")]),
        ]
    if user in READERS:
        return [
            ([SUB], "ingress", [keys.all()]),
            ([SUB], "egress", [keys.all()]),
            ([PUT], "egress", [keys.all()]),
            ([TOKEN], "ingress", [keys.alive(user, 0)]),
        ]
    if user == "launcher":
        return [
            ([SUB], "ingress", [keys.status_all(), keys.event_all()]),
            ([SUB], "egress", [keys.all()]),
            ([PUT], "egress", [keys.status_all(), keys.event_all()]),
            ([LSUB, LQUERY], "ingress", [keys.alive_all()]),
            ([TOKEN, REPLY], "egress", [keys.alive_all()]),
        ]
    raise ConfigError(f"unknown principal {user!r}; known: agent-<i>, {', '.join(OTHERS)}")


def access_control(keys: Keys, guardians: int) -> dict:
    """The router's `access_control` section for a swarm of `guardians` agents (default deny:
    anything not granted below is dropped by the router)."""
    rules, subjects, policies = [], [], []
    for user in users(guardians):
        ids = []
        for k, (messages, flow, exprs) in enumerate(_grants(keys, user)):
            rid = f"{user}-{k}"
            rules.append(_rule(rid, messages, flow, exprs))
            ids.append(rid)
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": f"{user}-policy", "rules": ids, "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


# ---- files ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tls:
    """Certificates for `tls/` endpoints (PEM files)."""

    ca: Path
    """the CA every client trusts (root_ca_certificate)"""
    cert: Path
    """the router's certificate, signed by `ca`, naming the router's host or IP"""
    key: Path
    """the router's private key"""


@dataclass(frozen=True)
class Profile:
    """The files of one swarm's secure profile."""

    directory: Path
    swarm: str
    guardians: int

    @property
    def router(self) -> Path:
        return self.directory / "router.json5"

    @property
    def dictionary(self) -> Path:
        return self.directory / "dictionary.txt"

    def config(self, user: str) -> Path:
        """The Zenoh config file (`--zenoh-config`) of principal `user`."""
        if user not in users(self.guardians):
            raise ConfigError(f"no credentials for {user!r} in {self.directory}")
        return self.directory / f"{user}.json5"


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def _tree(settings: dict[str, object]) -> dict:
    """{"a/b/c": v} -> {"a": {"b": {"c": v}}} (what a Zenoh JSON5 file holds)."""
    out: dict = {}
    for path, value in settings.items():
        node = out
        *head, last = path.split("/")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    return out


def write_profile(directory: Path, swarm: str, guardians: int, tls: Tls | None = None
                  ) -> Profile:
    """Fresh credentials for every principal, the router's config and one config per process.

    Passwords are 32 random bytes (urlsafe base64) from `secrets`. Zenoh's usrpwd exchange does
    not send the password itself, but without TLS the samples travel in clear.
    """
    keys = Keys(swarm)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    prof = Profile(directory, swarm, guardians)
    passwords = {u: secrets.token_urlsafe(32) for u in users(guardians)}
    _write_private(prof.dictionary, "".join(f"{u}:{p}\n" for u, p in passwords.items()))
    router: dict[str, object] = {
        "access_control": access_control(keys, guardians),
        "transport/auth/usrpwd/dictionary_file": str(prof.dictionary.resolve()),
    }
    if tls is not None:
        router["transport/link/tls/listen_certificate"] = str(Path(tls.cert).resolve())
        router["transport/link/tls/listen_private_key"] = str(Path(tls.key).resolve())
        router["transport/link/tls/root_ca_certificate"] = str(Path(tls.ca).resolve())
    _write_private(prof.router, json.dumps(_tree(router), indent=1) + "\n")
    for user, password in passwords.items():
        mine: dict[str, object] = {"transport/auth/usrpwd/user": user,
                                   "transport/auth/usrpwd/password": password}
        if tls is not None:
            mine["transport/link/tls/root_ca_certificate"] = str(Path(tls.ca).resolve())
        _write_private(prof.config(user), json.dumps(_tree(mine), indent=1) + "\n")
    (directory / "profile.json").write_text(json.dumps(
        {"swarm": swarm, "guardians": guardians, "tls": tls is not None}) + "\n")
    return prof


def load_profile(directory: Path) -> Profile:
    """A profile `write_profile` (or `mosquito credentials`) wrote earlier."""
    directory = Path(directory)
    try:
        meta = json.loads((directory / "profile.json").read_text())
        return Profile(directory, str(meta["swarm"]), int(meta["guardians"]))
    except (OSError, ValueError, KeyError, TypeError):
        raise ConfigError(f"{directory} holds no secure profile (profile.json); make one with "
                          "`mosquito credentials --swarm NAME --agents N --out DIR`") from None


# ---- a small PKI (openssl CLI) ----------------------------------------------------------------


def make_tls(directory: Path, hosts: list[str], name: str = "mosquito",
             days: int = 30) -> Tls:
    """A CA and a router certificate for `hosts` (IP addresses or DNS names), with the
    `openssl` command line. For test benches and labs; a fleet should use its own CA."""
    import ipaddress

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    ca_key, ca = directory / f"{name}-ca.key", directory / f"{name}-ca.pem"
    key, csr, cert = (directory / f"{name}-router{ext}" for ext in (".key", ".csr", ".pem"))
    alt = []
    for h in hosts:
        try:
            ipaddress.ip_address(h)
            alt.append(f"IP:{h}")
        except ValueError:
            alt.append(f"DNS:{h}")
    ext = directory / f"{name}-router.ext"
    ext.write_text(f"subjectAltName = {', '.join(alt)}\nbasicConstraints = CA:FALSE\n"
                   "keyUsage = digitalSignature, keyEncipherment\n"
                   "extendedKeyUsage = serverAuth, clientAuth\n")
    steps = [
        ["req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
         "-nodes", "-keyout", str(ca_key), "-out", str(ca), "-days", str(days),
         "-subj", f"/CN={name} test CA"],
        ["req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
         "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={hosts[0]}"],
        ["x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key),
         "-CAcreateserial", "-out", str(cert), "-days", str(days), "-extfile", str(ext)],
    ]
    for step in steps:
        try:
            r = subprocess.run(["openssl", *step], capture_output=True, text=True, timeout=60)
        except FileNotFoundError:
            raise ConfigError("TLS certificates need the openssl command; install it "
                              "(apt-get install openssl) or bring your own CA") from None
        if r.returncode != 0:
            raise ConfigError(f"openssl {step[0]} failed: {r.stderr.strip()[-300:]}")
    os.chmod(key, 0o600)
    os.chmod(ca_key, 0o600)
    return Tls(ca=ca, cert=cert, key=key)


def credentials_command(args) -> int:
    """The handler of `mosquito credentials`: write a profile (and with --tls-host a test CA),
    print how each process uses it."""
    from agent.config import load_scenario

    if args.agents is None and args.scenario is None:
        raise ConfigError("give --scenario (its swarm.n agents) or --agents N")
    n = args.agents
    if n is None:
        n = load_scenario(args.scenario).swarm.n
    tls = make_tls(args.out / "tls", args.tls_host) if args.tls_host else None
    prof = write_profile(args.out, args.swarm, n, tls)
    print(f"mosquito credentials: swarm {args.swarm}, {n} agents, in {args.out}\n"
          f"  router:  mosquito router --zenoh-config {prof.router} --listen "
          f"{'tls' if tls else 'tcp'}/0.0.0.0:7447\n"
          f"  agent i: python -m agent --id i --zenoh-config {args.out}/agent-i.json5 "
          "--connect ...\n"
          f"  others:  --zenoh-config {args.out}/<world|gs|recorder|viewer|operator|"
          "launcher>.json5", flush=True)
    return 0
