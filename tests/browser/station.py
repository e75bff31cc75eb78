"""The remote station's page in a real browser (Debian's chromium, headless, driven by
Playwright, its fake microphone playing VOICE_WAV in a loop): waits for the video (WHEP) to
decode 100 frames or 15 s to pass, turns the microphone on (WHIP), clicks the polar plot at a
room direction, waits for the page to say the remote is in control and the heading to reach it,
saves a screenshot, waits for the station to be killed (the run's fault) and the page to play
again, and closes the microphone's connection. Prints one JSON line of what the page showed and
sent; run by tests/it/browser.rs, which checks the robot's own event log and loudspeaker
against it.

usage: station.py URL AZIMUTH_DEG SCREENSHOT VOICE_WAV
"""
import json
import math
import sys
import time

from playwright.sync_api import sync_playwright

url, azimuth, screenshot, voice = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]

# One kind of RTP stats of a peer connection of the page, as a dict.
STATS = """async ([peer, type, kind]) => {
    if (!window[peer]) return {};
    let found = {};
    (await window[peer].getStats()).forEach((s) => {
        if (s.type === type && s.kind === kind) found = s;
    });
    return JSON.parse(JSON.stringify(found));
}"""

# Watches the page's connections every 100 ms: the longest wait between two decoded frames
# (across connections, once the first came), how many video connections there were, and the
# microphone packets every microphone connection sent.
MONITOR = """() => {
    const m = { worst_stall_ms: 0, watches: 0, mic_sent: new Map() };
    window.avatarMonitor = m;
    let pc = null, frames = 0, last = null;
    setInterval(async () => { try {
        const now = performance.now();
        if (window.avatarMic) {
            (await window.avatarMic.getStats()).forEach((s) => {
                if (s.type === "outbound-rtp" && s.kind === "audio") m.mic_sent.set(window.avatarMic, s.packetsSent);
            });
        }
        if (!window.avatarPeer) return;
        if (window.avatarPeer !== pc) { pc = window.avatarPeer; frames = 0; m.watches += 1; }
        let n = 0;
        (await pc.getStats()).forEach((s) => {
            if (s.type === "inbound-rtp" && s.kind === "video") n = s.framesDecoded || 0;
        });
        if (n > frames) {
            if (last !== null) m.worst_stall_ms = Math.max(m.worst_stall_ms, now - last);
            last = now;
            frames = n;
            m.frames_since_watch = n;
        }
    } catch (e) { /* a connection closed under us: the next tick sees the new one */ } }, 100);
}"""

with sync_playwright() as p:
    browser = p.chromium.launch(
        executable_path="/usr/bin/chromium",
        args=[
            "--no-sandbox",
            "--use-fake-ui-for-media-stream",
            "--use-fake-device-for-media-stream",
            f"--use-file-for-fake-audio-capture={voice}",
        ],
    )
    context = browser.new_context(viewport={"width": 1500, "height": 950})
    context.grant_permissions(["microphone"])
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    opened = time.monotonic()
    page.goto(url)
    page.evaluate(MONITOR)
    decoded = 0
    while time.monotonic() - opened < 15 and decoded < 100:
        page.wait_for_timeout(250)
        decoded = page.evaluate(STATS, ["avatarPeer", "inbound-rtp", "video"]).get("framesDecoded", 0)
    decoded_after_s = time.monotonic() - opened
    room_sound = page.evaluate(STATS, ["avatarPeer", "inbound-rtp", "audio"])
    page.click("#mic")
    page.wait_for_function("window.avatarMic && window.avatarMic.connectionState === 'connected'", timeout=10000)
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
    # The run kills the station: the page connects again and frames come.
    page.wait_for_function(
        "window.avatarMonitor.watches >= 2 && window.avatarMonitor.frames_since_watch > 30", timeout=60000
    )
    # The microphone's connection closed: nothing is sent after these counts.
    page.evaluate("window.avatarMic.close()")
    page.wait_for_timeout(300)
    mic_sent = page.evaluate("[...window.avatarMonitor.mic_sent.values()].reduce((a, b) => a + b, 0)")
    monitor = page.evaluate("({ worst_stall_ms: window.avatarMonitor.worst_stall_ms, watches: window.avatarMonitor.watches })")
    page.wait_for_timeout(1000)
    shown = {
        "frames_decoded": decoded,
        "room_audio_packets": room_sound.get("packetsReceived", 0),
        "mic_packets_sent": mic_sent,
        "worst_video_stall_s": round(monitor["worst_stall_ms"] / 1000, 2),
        "video_connections": monitor["watches"],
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
