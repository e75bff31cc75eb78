"""Glass-to-glass latency of the remote station's video, read in a real browser (Debian's
chromium, headless, driven by Playwright): the run's camera stamps each frame with the wall
clock as it hands it on (`stamp_wall_clock`, src/station/stamp.rs); for each frame the page
shows, this reads the stamp back from the picture and subtracts it from the time the browser
composites it (`requestVideoFrameCallback`'s expected display time). Same machine, same clock.
Prints one JSON line: the latencies in milliseconds, after the first second of video.

usage: latency.py URL FRAMES
"""
import json
import sys

from playwright.sync_api import sync_playwright

url, frames = sys.argv[1], int(sys.argv[2])

READ = """(frames) => new Promise((done) => {
    const video = document.getElementById("video");
    const canvas = document.createElement("canvas");
    canvas.width = 256; canvas.height = 32;
    const g = canvas.getContext("2d", { willReadFrequently: true });
    const out = [];
    let first = null;
    const onFrame = (now, meta) => {
        g.drawImage(video, 0, 0, 256, 32, 0, 0, 256, 32);
        const px = g.getImageData(0, 0, 256, 32).data;
        let stamp = 0;
        for (let bit = 0; bit < 32; bit++) {
            const x = (bit % 16) * 16 + 8, y = Math.floor(bit / 16) * 16 + 8;
            stamp = stamp * 2 + (px[(y * 256 + x) * 4] > 128 ? 1 : 0);
        }
        const shown = performance.timeOrigin + meta.expectedDisplayTime;
        let ms = (Math.floor(shown) % 4294967296) - stamp;
        if (ms < -2147483648) ms += 4294967296;
        if (first === null) first = now;
        if (now - first > 1000) out.push(ms);
        if (out.length >= frames) done(out); else video.requestVideoFrameCallback(onFrame);
    };
    video.requestVideoFrameCallback(onFrame);
})"""

with sync_playwright() as p:
    browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
    page = browser.new_page(viewport={"width": 1500, "height": 950})
    page.goto(url)
    page.wait_for_function("document.getElementById('video').videoWidth > 0", timeout=20000)
    latencies = page.evaluate(READ, frames)
    print(json.dumps({"latencies_ms": latencies}))
    browser.close()
