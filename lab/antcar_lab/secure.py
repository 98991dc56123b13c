"""`antcar secure init DIR`: the files of the secure bus profile (docs/security.md).

    antcar secure init DIR [--host 192.168.1.20 --host antcar.local] [--force]
                           [--installed-at /etc/antcar/secure]

writes into DIR (created with mode 0700):
- `ca.pem`, `ca.key`: the certificate authority (keep `ca.key` off the robot if you can);
- `router.pem`, `router.key`: the router's certificate, for 127.0.0.1, localhost and each
  `--host` (the names clients dial);
- `<identity>.pem`, `<identity>.key` for each of `antcar_lab.acl.IDENTITIES`;
- `passwords.txt`: the router's usrpwd dictionary (`user:password` lines, random passwords);
- `router.json5`: the router's zenoh config (TLS only, mutual TLS, usrpwd, the ACL);
- `<identity>.json5`: that identity's client overlay, for `ANTCAR_ZENOH_CONFIG`.

Private keys, passwords and configs holding passwords are mode 0600. Nothing here is ever
committed: DIR is made on the machine that uses it.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from pathlib import Path

from antcar.files import output_folder
from antcar_lab import acl, certs

LOCAL_HOSTS = ("127.0.0.1", "localhost")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    commands = parser.add_subparsers(dest="secure_command", required=True)
    init = commands.add_parser("init", help="make a CA, certificates, credentials and configs")
    init.add_argument("dir", type=Path, help="directory to write (created, mode 0700)")
    init.add_argument("--host", action="append", default=[],
                      help="a name or address clients use for the router (repeatable)")
    init.add_argument("--force", action="store_true",
                      help="replace the files of an existing profile (a rotation)")
    init.add_argument("--installed-at", type=Path,
                      help="where DIR will be on the machine that uses it (e.g. "
                      "/etc/antcar/secure on the robot): the configs name their files there "
                      "(default: DIR itself)")


def run(args: argparse.Namespace) -> int:
    try:
        written = init(args.dir, tuple(args.host), args.force, args.installed_at)
    except OSError as exc:  # FileExistsError, OutputFolderError
        print(f"antcar secure init: {exc}", file=sys.stderr)
        return 2
    print(f"secure profile in {args.dir}: {len(written)} files, identities "
          f"{', '.join(acl.IDENTITIES)}")
    return 0


def init(directory: Path, hosts: tuple[str, ...] = (), force: bool = False,
         installed_at: Path | None = None) -> list[Path]:
    """Write the whole profile into `directory`; returns the files written. The configs name
    their certificates and keys under `installed_at` (default: `directory`)."""
    directory = directory.resolve()
    where = str(installed_at or directory)
    if directory.exists() and not directory.is_dir():
        raise FileExistsError(f"{directory} is a file, not a folder")
    if (directory / "ca.pem").exists():
        if not force:
            raise FileExistsError(f"{directory} already holds a profile (ca.pem); "
                                  "--force replaces it (every client needs the new files)")
    elif directory.exists() and any(directory.iterdir()):
        # keys must not land among someone's files, nor their folder's mode change
        raise FileExistsError(f"{directory} is not empty and holds no profile: choose a new "
                              "or empty folder")
    made = not directory.exists()
    output_folder(directory)
    if made:
        directory.chmod(0o700)  # only a folder made here: the keys in it are 0600 regardless
    written: list[Path] = []
    ca = certs.new_ca()
    written += _pair(directory, "ca", ca.certificate, ca.key)
    router_cert, router_key = certs.issue(ca, "router", (*LOCAL_HOSTS, *hosts), server=True)
    written += _pair(directory, "router", router_cert, router_key)
    passwords = {identity: secrets.token_urlsafe(24) for identity in acl.IDENTITIES}
    for identity in acl.IDENTITIES:
        written += _pair(directory, identity, *certs.issue(ca, identity))
        written.append(_private_text(directory / f"{identity}.json5", json.dumps(
            acl.client_config(where, identity, passwords[identity]), indent=1)))
    written.append(_private_text(directory / "passwords.txt", "".join(
        f"{identity}:{password}\n" for identity, password in passwords.items())))
    router = acl.router_config(where, ["tls/127.0.0.1:7447"])
    written.append(_private_text(directory / "router.json5", json.dumps(router, indent=1)))
    return written


def _pair(directory: Path, name: str, certificate, key) -> list[Path]:
    cert_path, key_path = directory / f"{name}.pem", directory / f"{name}.key"
    certs.write_certificate(cert_path, certificate)
    certs.write_key(key_path, key)
    return [cert_path, key_path]


def _private_text(path: Path, text: str) -> Path:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(text)
    return path
