"""``copa deploy certs --out DIR [--fleet F] --robots ugv:ugv1 uav:uav1 sim:sim1 ...``: the fleet's
private CA, one certificate and key per identity, and the fleet's access control
(``common.security``: layout, naming, rights). Run it on a trusted machine; copy to each robot
``ca.pem``, ``acl.json`` and its own ``<role>-<id>.pem`` / ``.key`` (``deploy/README.md``).
"""

from __future__ import annotations

import argparse
import sys

from common import cliargs
from common.node import ExitStatus, run_node


def _identity_spec(text: str):
    from common.security import Identity

    try:
        return Identity.parse(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def register(sub) -> None:
    """Add ``deploy`` (and ``deploy certs``) to the ``copa`` subcommands."""
    p = sub.add_parser("deploy", help="deployment helpers: the fleet's certificates and access control",
                       description="Deployment helpers (deploy/README.md).")
    nested = p.add_subparsers(dest="deploy_command", metavar="DEPLOY_COMMAND")
    c = nested.add_parser(
        "certs", help="make (or extend) a fleet's CA, per-robot certificates and access control",
        description="Make a fleet's private CA (ECDSA P-256), a certificate + key per identity (CN = role/id; "
                    "keys 0600) and acl.json (default deny; each identity may publish only its own keys). "
                    "An existing DIR of the same fleet is extended (its CA signs the new identities).")
    c.add_argument("--out", type=cliargs.output_dir, required=True, metavar="DIR",
                   help="PKI directory to write (created 0700; e.g. ~/.copa/pki, or /etc/copa/pki on a robot)")
    c.add_argument("--fleet", type=cliargs.key_chunk, default="default", help="fleet name (default: default)")
    c.add_argument("--robots", type=_identity_spec, nargs="+", required=True, metavar="ROLE:ID[@HOST,...]",
                   help="identities: role ugv|uav|sim|observer|router, id, optional extra certificate "
                        "host names / IPs (e.g. ugv:ugv1@192.168.10.2,ugv1.lan)")
    c.add_argument("--days", type=cliargs.bounded(int, 1, 36500, name="integer in [1, 36500]"), default=365,
                   help="validity of the identities' certificates (days, default 365)")
    c.add_argument("--ca-days", type=cliargs.bounded(int, 1, 36500, name="integer in [1, 36500]"), default=3650,
                   help="validity of a new CA (days, default 3650)")
    c.set_defaults(func=_certs)
    p.set_defaults(func=lambda _a: (p.print_help(), int(ExitStatus.CONFIG_ERROR))[1])


def _certs(args: argparse.Namespace) -> int:
    def body(_stop) -> ExitStatus:
        from common.security import make_pki

        rep = make_pki(args.out, args.fleet, args.robots, days=args.days, ca_days=args.ca_days)
        print(f"PKI of fleet {rep.fleet} in {rep.out_dir}: CA {'made' if rep.ca_created else 'kept'}; "
              f"{len(rep.created)} new identit{'y' if len(rep.created) == 1 else 'ies'} "
              f"({', '.join(i.cn for i in rep.created) or 'none'}); {len(rep.identities)} in acl.json")
        if any(i.role == "sim" for i in rep.identities) and any(i.role in ("ugv", "uav") for i in rep.identities):
            print("note: a sim identity may publish every robot's encoder ticks and camera frames: "
                  "keep sim identities out of fleets with real robots", file=sys.stderr)
        return ExitStatus.OK

    return run_node("copa deploy certs", body)
