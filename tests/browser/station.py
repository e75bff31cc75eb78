"""The remote station's page in a real browser (Debian's chromium, headless, driven by
Playwright): waits for the video (WHEP) to decode 100 frames or 15 s to pass, then clicks the
polar plot at a room direction, waits for the page to say the remote is in control and the
heading to reach it, and saves a screenshot. Prints one JSON line of what the page showed; run by tests/it/browser.rs,
which checks the robot's own event log against the click.

usage: station.py URL AZIMUTH_DEG SCREENSHOT
"""
import json
import math
import sys
import time

from playwright.sync_api import sync_playwright

url, azimuth, screenshot = sys.argv[1], float(sys.argv[2]), sys.argv[3]

with sync_playwright() as p:
    browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
    page = browser.new_page(viewport={"width": 1500, "height": 950})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    opened = time.monotonic()
    page.goto(url)
    decoded = 0
    while time.monotonic() - opened < 15 and decoded < 100:
        page.wait_for_timeout(250)
        decoded = page.evaluate(
            """async () => {
                if (!window.avatarPeer) return 0;
                let n = 0;
                (await window.avatarPeer.getStats()).forEach((s) => {
                    if (s.type === "inbound-rtp" && s.kind === "video") n = s.framesDecoded || 0;
                });
                return n;
            }"""
        )
    decoded_after_s = time.monotonic() - opened
    video_size = page.evaluate("[document.getElementById('video').videoWidth, document.getElementById('video').videoHeight]")
    page.wait_for_function("document.getElementById('heading').textContent !== '-'", timeout=15000)
    # The plot is the room from above: 0° up, counter-clockwise positive, radius 160 of 360.
    plot = page.locator("#polar").bounding_box()
    a = math.radians(azimuth)
    x = 180 - 100 * math.sin(a)
    y = 180 - 100 * math.cos(a)
    page.mouse.click(plot["x"] + x * plot["width"] / 360, plot["y"] + y * plot["height"] / 360)
    page.wait_for_function("document.getElementById('side').className === 'remote'", timeout=10000)
    page.wait_for_function(
        f"Math.abs(parseFloat(document.getElementById('heading').textContent) - {azimuth}) < 2",
        timeout=20000,
    )
    page.wait_for_timeout(1500)
    page.screenshot(path=screenshot)
    shown = {
        "frames_decoded": decoded,
        "decoded_after_s": round(decoded_after_s, 2),
        "video_size": video_size,
        "side": page.locator("#side").text_content(),
        "heading": page.locator("#heading").text_content(),
        "decision": page.locator("#decision").text_content(),
        "error": page.locator("#error").text_content(),
        "page_errors": errors,
    }
    print(json.dumps(shown))
    browser.close()
