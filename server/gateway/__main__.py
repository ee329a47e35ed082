"""`python -m gateway [--host H] [--port P]` from server/: the gateway under uvicorn. Everything
else is configured by RENDASUNDER_* environment variables (config.py)."""
import argparse
import logging

import uvicorn

from .app import create_app
from .config import Config


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m gateway", description=__doc__)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    a = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    # ws_max_size: a hard cap above which uvicorn drops the connection; smaller oversized messages
    # get a protobuf error from the session (Config.max_message_bytes).
    uvicorn.run(create_app(Config.from_env()), host=a.host, port=a.port, ws_max_size=1 << 20,
                log_level="info", access_log=False)


if __name__ == "__main__":
    main()
