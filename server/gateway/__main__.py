"""`python -m gateway [--host H] [--port P] [--insecure]` from server/: the gateway under uvicorn.
Everything else is configured by RENDASUNDER_* environment variables (config.py).

It fails closed. Bound to a loopback address it answers only requests for a loopback host name
(DNS rebinding would otherwise let a web page reach it under its own name), and
RENDASUNDER_ALLOWED_HOSTS adds names. Bound to any other address it needs RENDASUNDER_TOKEN,
unless told --insecure (RENDASUNDER_INSECURE=1)."""
import argparse
import ipaddress
import logging
import os
import sys

import uvicorn

from .app import create_app
from .config import Config


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m gateway", description=__doc__)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--insecure", action="store_true",
                   help="serve a non-loopback address without RENDASUNDER_TOKEN")
    a = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    config = Config.from_env()
    insecure = a.insecure or os.environ.get("RENDASUNDER_INSECURE", "") == "1"
    if not loopback(a.host) and not config.token and not insecure:
        sys.exit(f"python -m gateway: refusing to serve {a.host} without a token: set "
                 "RENDASUNDER_TOKEN, or pass --insecure (RENDASUNDER_INSECURE=1) on a trusted network")
    if loopback(a.host):
        config.allowed_hosts = ["localhost", "127.0.0.1", *config.allowed_hosts]
    # ws_max_size: a hard cap above which uvicorn drops the connection; smaller oversized messages
    # get a protobuf error from the session (Config.max_message_bytes).
    uvicorn.run(create_app(config), host=a.host, port=a.port, ws_max_size=1 << 20,
                log_level="info", access_log=False)


def loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


if __name__ == "__main__":
    main()
