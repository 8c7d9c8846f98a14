#!/usr/bin/env python3
"""Write a zenohd config for a fleet: mutual TLS, and access control by certificate name.

    python3 deploy/make-router-config.py --vehicle car-01 --vehicle car-02 > router-mtls.json5

Every identity is the common name of its certificate (made by `deploy/make-certs.sh`). Nothing is
allowed unless a rule below allows it (`default_permission: deny`), so a name missing here, or a
connection without a certificate, can do nothing at all. Per identity:

- a car `<id>` publishes only `<prefix>/<id>/frame` and `.../telemetry`, subscribes only to its
  own `instruction` and `control`, and announces only its own liveliness token;
- the advisor subscribes to every car's frames and publishes every car's instructions;
- the operator publishes `control` and watches telemetry and presence.

Rules are written for the router's side of each link: `ingress` is what a remote sends to the
router, `egress` what the router forwards to it. A message passes only where both are allowed, so
a car cannot receive another car's instructions even if its subscription slipped through. A
publisher sends only where it knows of a subscriber, so the router must also be allowed to pass
subscriber declarations on (`egress` `declare_subscriber`): the advisor's `<prefix>/*/frame` to
the cars, each car's `instruction` to the advisor. A rule's key expression must include the
message's whole key expression, which is why those rules name `<prefix>/*/...`.

Standard library only: it runs on any box that has Python, zenohd's included.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

# The same rules as shared/keys.py, which this script cannot import on a bare router box.
ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
PREFIX = re.compile(r"[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*")


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, object]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    }


def _car_rules(prefix: str, car: str) -> list[dict[str, object]]:
    own = f"{prefix}/{car}"
    return [
        _rule(f"{car}-sends", "ingress", ["put"], [f"{own}/frame", f"{own}/telemetry"]),
        _rule(
            f"{car}-sends-presence", "ingress", ["liveliness_token"], [f"{prefix}/@vehicle/{car}"]
        ),
        _rule(
            f"{car}-listens",
            "ingress",
            ["declare_subscriber"],
            [f"{own}/instruction", f"{own}/control"],
        ),
        _rule(f"{car}-receives", "egress", ["put"], [f"{own}/instruction", f"{own}/control"]),
        _rule(
            f"{car}-sees-listeners",
            "egress",
            ["declare_subscriber"],
            [f"{prefix}/*/frame", f"{prefix}/*/telemetry"],
        ),
    ]


def _advisor_presence_rules(prefix: str) -> list[dict[str, object]]:
    # An advisor may forget a car's state when the car's token goes away, and it watches the
    # other advisors' tokens to split the cars among the live replicas (advisor_server.fleet).
    watched = [f"{prefix}/@vehicle/*", f"{prefix}/@advisor/*"]
    return [
        _rule(
            "advisor-watches-presence",
            "ingress",
            ["declare_liveliness_subscriber", "liveliness_query"],
            watched,
        ),
        _rule("advisor-sees-presence", "egress", ["liveliness_token"], watched),
    ]


def _advisor_rules(prefix: str) -> list[dict[str, object]]:
    return [
        _rule("advisor-sends", "ingress", ["put"], [f"{prefix}/*/instruction"]),
        _rule("advisor-sends-presence", "ingress", ["liveliness_token"], [f"{prefix}/@advisor/*"]),
        _rule("advisor-listens", "ingress", ["declare_subscriber"], [f"{prefix}/*/frame"]),
        _rule("advisor-receives", "egress", ["put"], [f"{prefix}/*/frame"]),
        _rule(
            "advisor-sees-listeners", "egress", ["declare_subscriber"], [f"{prefix}/*/instruction"]
        ),
        *_advisor_presence_rules(prefix),
    ]


def _operator_rules(prefix: str) -> list[dict[str, object]]:
    watched = [f"{prefix}/*/telemetry"]
    presence = [f"{prefix}/@vehicle/*", f"{prefix}/@advisor/*"]
    return [
        _rule("operator-sends", "ingress", ["put"], [f"{prefix}/*/control"]),
        _rule("operator-listens", "ingress", ["declare_subscriber"], watched),
        _rule("operator-receives", "egress", ["put"], watched),
        _rule("operator-sees-listeners", "egress", ["declare_subscriber"], [f"{prefix}/*/control"]),
        _rule(
            "operator-watches-presence",
            "ingress",
            ["declare_liveliness_subscriber", "liveliness_query"],
            presence,
        ),
        _rule("operator-sees-presence", "egress", ["liveliness_token"], presence),
    ]


def access_control(
    prefix: str, vehicles: list[str], advisor_cn: str, operator_cn: str
) -> dict[str, object]:
    """The `access_control` section: one subject and one policy per identity."""
    groups = [(car, car, _car_rules(prefix, car)) for car in vehicles]
    groups.append(("advisor", advisor_cn, _advisor_rules(prefix)))
    groups.append(("operator", operator_cn, _operator_rules(prefix)))
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [rule for _, _, rules in groups for rule in rules],
        "subjects": [{"id": subject, "cert_common_names": [cn]} for subject, cn, _ in groups],
        "policies": [
            {"id": subject, "rules": [rule["id"] for rule in rules], "subjects": [subject]}
            for subject, _, rules in groups
        ],
    }


def router_config(args: argparse.Namespace) -> dict[str, object]:
    tls_dir = args.tls_dir.rstrip("/")
    return {
        "mode": "router",
        "listen": {"endpoints": args.listen},
        # Multicast scouting would let unknown sessions on the LAN find the router; cars are
        # configured with its address instead.
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": f"{tls_dir}/ca.pem",
                    "listen_certificate": f"{tls_dir}/{args.name}.pem",
                    "listen_private_key": f"{tls_dir}/{args.name}.key",
                    "enable_mtls": True,
                }
            }
        },
        "access_control": access_control(
            args.prefix, args.vehicle, args.advisor_cn, args.operator_cn
        ),
    }


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicle", action="append", default=[], metavar="ID", required=True)
    parser.add_argument("--prefix", default="codriver", help="key prefix (codriver)")
    parser.add_argument("--advisor-cn", default="advisor", help="the server's CN (advisor)")
    parser.add_argument("--operator-cn", default="operator", help="the operator's CN (operator)")
    parser.add_argument("--name", default="router", help="the router's own certificate (router)")
    parser.add_argument("--tls-dir", default="/etc/codriver/tls", help="where the PEM files are")
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="default tls/[::]:7447 (repeatable)"
    )
    args = parser.parse_args(argv)
    args.listen = args.listen or ["tls/[::]:7447"]
    if PREFIX.fullmatch(args.prefix) is None:
        parser.error(f"prefix {args.prefix!r} must be '/'-separated chunks of [A-Za-z0-9_-]")
    for name in (*args.vehicle, args.advisor_cn, args.operator_cn, args.name):
        if ID.fullmatch(name) is None:
            parser.error(f"{name!r} must be 1-64 characters of [A-Za-z0-9_-]")
    if len(set(args.vehicle)) != len(args.vehicle):
        parser.error("each --vehicle once")
    # Subject and rule ids are named after the identity, so they must stay distinct.
    if {"advisor", "operator", args.advisor_cn, args.operator_cn} & set(args.vehicle):
        parser.error("a vehicle may not share a name with the advisor or the operator")
    return args


def render(argv: list[str]) -> str:
    """The config as json5 text (plain JSON, which json5 readers accept), saying how it was made."""
    header = "// Made by: python3 deploy/make-router-config.py " + " ".join(argv) + "\n"
    return header + json.dumps(router_config(parse_args(argv)), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render(sys.argv[1:]))
