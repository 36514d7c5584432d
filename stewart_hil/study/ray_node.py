"""Ray on loopback: ``python -m stewart_hil.study.ray_node start ...`` is ``ray start`` for nodes
that all live on this machine.

Ray (2.61) replaces a loopback node address (``--node-ip-address=127.0.0.1``, or
``ray.init(_node_ip_address="127.0.0.1")``) by the machine's outward address and then binds its
servers to that address and to 0.0.0.0 (measured here with ``ss -ltnp``: the GCS, the raylets,
every worker, the dashboard agent). :func:`keep_loopback` leaves a loopback address as it is:
every server of such a node binds 127.0.0.1. The local Ray of ``stewart-hil campaign`` starts
under it; this module's command is Ray's own ``ray`` command under it, for a head and workers on
one machine (the tests' two-node cluster). Nodes on other machines use plain ``ray start`` with
their real address (docs/study.md).
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from typing import Iterator


def quiet_env() -> None:
    """No usage statistics: Ray would send them over the network."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")


@contextmanager
def keep_loopback() -> Iterator[None]:
    """While inside, Ray keeps a loopback node address instead of resolving it outward."""
    import ray._private.services as services

    try:
        from ray._common.network_utils import is_localhost
    except ImportError:      # another Ray: the same test
        def is_localhost(host: str) -> bool:
            return host in ("localhost", "127.0.0.1", "::1")

    original = getattr(services, "resolve_ip_for_localhost", None)
    if original is None:     # a Ray that does not resolve loopback addresses outward
        yield
        return

    def resolve(host: str) -> str:
        return host if host and is_localhost(host) else original(host)

    services.resolve_ip_for_localhost = resolve
    try:
        yield
    finally:
        services.resolve_ip_for_localhost = original


def main(argv: list[str] | None = None) -> int:
    """Run ``ray ARGV`` (default: this command line) with loopback node addresses kept."""
    quiet_env()
    from ray.scripts.scripts import main as ray_main

    sys.argv = ["ray"] + list(sys.argv[1:] if argv is None else argv)
    with keep_loopback():
        try:
            ray_main()
        except SystemExit as exc:
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
