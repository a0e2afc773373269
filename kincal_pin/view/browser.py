"""Screenshots of pages by headless Chromium (Debian's ``chromium``), for PNG exports and
browser tests. Chromium renders WebGL in software (SwiftShader), so no GPU is needed."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..errors import KincalError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    env = os.environ.get("KINCAL_CHROMIUM")
    if env:
        return env
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(page: str | os.PathLike, png: str | os.PathLike, size=(1280, 800),
               wait_ms: int = 6000) -> Path:
    """Render the HTML file ``page`` and write a PNG screenshot to ``png``."""
    exe = find_chromium()
    if exe is None:
        raise KincalError("no Chromium found for --png (install Debian's 'chromium', or set "
                          "KINCAL_CHROMIUM to a Chrome/Chromium executable)")
    page, png = Path(page).resolve(), Path(png).resolve()
    with tempfile.TemporaryDirectory(prefix="kincal-chromium-") as profile:
        cmd = [exe, "--headless=new", "--no-sandbox", "--disable-gpu",
               "--enable-unsafe-swiftshader",
               "--use-angle=swiftshader", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run",
               "--hide-scrollbars",
               f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
               f"--virtual-time-budget={wait_ms}", f"--screenshot={png}", page.as_uri()]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if r.returncode != 0 or not png.exists():
        raise KincalError(f"Chromium failed to screenshot {page}: {r.stderr.strip()[-500:]}")
    return png
