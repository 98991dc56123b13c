"""The secure profile's identities and access-control list, as zenoh 1.10 configuration.

Every client authenticates twice to the router: a client certificate signed by the profile's CA
(mutual TLS) whose common name is its identity, and the identity's user name and password
(usrpwd). The router's ACL subjects require both. The ACL denies by default and allows, for
each identity, only what `PERMISSIONS` lists:

- every identity may put, reply, declare queryables and liveliness tokens under its own
  service key, `antcar/*/<identity>/**` (a service publishes only its own topics);
- only `mushroom` and `teleop` own a `drive_cmd` topic, so only they can move the car;
- the command topics of other services (`pi/control`, `mushroom/control`, `drive/estop`,
  `drive/control`) may be put by `operator` (lab tools, `antcar up`) and `teleop`;
- the memory queryable (get: read it; get with a payload: replace it) may be queried by
  `operator` only;
- anyone authenticated may subscribe, ask a status and read liveliness.

The router itself is matched by nothing here: it routes. What leaves the router towards a
client (egress) is allowed on `antcar/**`; what a client may send in (ingress) is the list.
"""

from __future__ import annotations

SERVICES = ("camera", "pi", "mushroom", "drive")
IDENTITIES = (*SERVICES, "teleop", "operator")
# the lab tools open their bus under these service names; their keys belong to `operator`
OPERATOR_NAMESPACES = ("operator", "experiment", "bench")

OWN_MESSAGES = ("put", "delete", "reply", "declare_queryable", "liveliness_token")
READ_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
COMMANDS_OF_OTHERS = ("antcar/*/pi/control", "antcar/*/mushroom/control", "antcar/*/drive/estop",
                      "antcar/*/drive/control")
MEMORY = "antcar/*/mushroom/memory"
STATUS = "antcar/*/*/status"


def own_keys(identity: str) -> list[str]:
    names = OPERATOR_NAMESPACES if identity == "operator" else (identity,)
    return [f"antcar/*/{name}/**" for name in names]


def permissions(identity: str) -> list[tuple[str, tuple[str, ...], list[str]]]:
    """(rule name, messages, key expressions) that `identity` may send in to the router."""
    rules = [
        ("own", OWN_MESSAGES, own_keys(identity)),
        ("read", READ_MESSAGES, ["antcar/**"]),
        ("status", ("query",), [STATUS]),
    ]
    if identity in ("operator", "teleop"):
        rules.append(("commands", ("put",), list(COMMANDS_OF_OTHERS)))
    if identity == "operator":
        rules.append(("memory", ("query",), [MEMORY]))
    return rules


def access_control() -> dict:
    """The router's `access_control` table."""
    rules = [{"id": "deliver", "permission": "allow", "flows": ["egress"],
              "messages": [*OWN_MESSAGES, *READ_MESSAGES, "query"], "key_exprs": ["antcar/**"]}]
    subjects, policies = [], []
    for identity in IDENTITIES:
        subjects.append({"id": identity, "cert_common_names": [identity],
                         "usernames": [identity]})
        names = []
        for name, messages, key_exprs in permissions(identity):
            rule_id = f"{identity}-{name}"
            rules.append({"id": rule_id, "permission": "allow", "flows": ["ingress"],
                          "messages": list(messages), "key_exprs": key_exprs})
            names.append(rule_id)
        policies.append({"id": identity, "rules": ["deliver", *names], "subjects": [identity]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_config(directory: str, listen: list[str]) -> dict:
    """The router's zenoh config: TLS only (mutual), usrpwd, the ACL."""
    return {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "shared_memory": {"enabled": False},
            "link": {"protocols": ["tls"], "tls": {
                "root_ca_certificate": f"{directory}/ca.pem",
                "listen_certificate": f"{directory}/router.pem",
                "listen_private_key": f"{directory}/router.key",
                "enable_mtls": True,
            }},
            "auth": {"usrpwd": {"dictionary_file": f"{directory}/passwords.txt"}},
        },
        "access_control": access_control(),
    }


def client_config(directory: str, identity: str, password: str) -> dict:
    """An identity's client overlay (ANTCAR_ZENOH_CONFIG): its certificate and credentials.

    Mode and endpoints are not in it: `antcar.bus.BusConfig` sets those.
    """
    return {
        "transport": {
            "link": {"tls": {
                "root_ca_certificate": f"{directory}/ca.pem",
                "connect_certificate": f"{directory}/{identity}.pem",
                "connect_private_key": f"{directory}/{identity}.key",
                "enable_mtls": True,
            }},
            "auth": {"usrpwd": {"user": identity, "password": password}},
        },
    }
