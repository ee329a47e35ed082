"""Debian's Chromium, headless, driven by Playwright, for the tests of the browser client.

The client served is client-web/dist (`make build`), or RENDASUNDER_CLIENT_DIST if set (a
separate `vite build --outDir` while another build is in progress)."""
from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from gateway_harness import ROOT

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DIST = Path(os.environ.get("RENDASUNDER_CLIENT_DIST", ROOT / "client-web" / "dist"))
# What headless Chromium needs on this machine, and nothing that reaches the network.
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def available() -> bool:
    """Whether Chromium and a built client are here (tests skip without them)."""
    return Path(CHROMIUM).exists() and (DIST / "index.html").exists()


@contextmanager
def browser_context(playwright, **options):
    """A persistent context on a fresh profile, removed afterwards. `options` go to
    launch_persistent_context (viewport, device_scale_factor, has_touch, is_mobile...)."""
    profile = tempfile.mkdtemp(prefix="rendasunder-chromium-")
    ctx = playwright.chromium.launch_persistent_context(
        profile, executable_path=CHROMIUM, headless=True, args=ARGS, **options)
    try:
        yield ctx
    finally:
        ctx.close()
        shutil.rmtree(profile, ignore_errors=True)
