#!/usr/bin/env python3
"""How much of a set of meetings' speech time any robot could show its speakers in view
(`view_share`, docs/design.md section 8: every person speaking at that instant within the
camera's 60° view), and about how much it could have them centred (`centered_share`: the
middle of everyone speaking when they fit in the view less 10°, else the newest speaker, within
10° of the heading; the metric's episodes keep an exchange's middle through its pauses, which
this does not, so it is an estimate). Two bounds, from the scenario files alone:

- an instant oracle, always turned to the right place at once: only people too far apart to be
  framed together are lost;
- a reactive oracle that knows who speaks but, like the pipeline, can only start turning once
  0.3 s of a voice has been heard (its first DOA), then turns at the base's top rate (the
  pipeline's `max_rate_dps`, reached at once: a bound, since the real base accelerates) toward
  the middle of everyone speaking when they fit in the view less 10°, else toward the newest
  speaker.

Usage: python3 scripts/view-share-bound.py DIR [PIPELINE]   (DIR: a folder of `avatar scenarios
generate`; PIPELINE: the pipeline file whose base's rate to take, pipelines/meeting.toml by
default)
"""
import glob
import math
import sys
import tomllib

HALF_VIEW_DEG = 30.0
FIT_DEG = 2 * HALF_VIEW_DEG - 10.0
CENTERED_DEG = 10.0
FIRST_DOA_S = 0.3
STEP_S = 0.01


def wrap(d):
    return (d + 180.0) % 360.0 - 180.0


def spread(angles):
    """The narrowest arc holding every angle."""
    if len(angles) < 2:
        return 0.0
    a = sorted(x % 360.0 for x in angles)
    gaps = [b - c for b, c in zip(a[1:], a)] + [a[0] + 360.0 - a[-1]]
    return 360.0 - max(gaps)


def circular_mean(angles):
    s = sum(math.sin(math.radians(x)) for x in angles)
    c = sum(math.cos(math.radians(x)) for x in angles)
    return math.degrees(math.atan2(s, c))


pipeline_path = sys.argv[2] if len(sys.argv) > 2 else "pipelines/meeting.toml"
with open(pipeline_path, "rb") as f:
    TURN_DPS = tomllib.load(f)["actor"]["base"]["params"]["max_rate_dps"]

speech = instant = reactive = still = centered = 0.0
for path in sorted(glob.glob(sys.argv[1] + "/*.toml")):
    with open(path, "rb") as f:
        s = tomllib.load(f)
    start = s["robot"]["heading_deg"]
    # Directions relative to the robot's starting heading, as the metrics take them.
    where = {p["name"]: wrap(p["azimuth_deg"] - start) for p in s["person"]}
    talks = [(u["who"], u["start_s"], u["start_s"] + u["duration_s"]) for u in s.get("utterance", [])]
    heading = target = 0.0
    for k in range(int(s["duration_s"] / STEP_S)):
        t = k * STEP_S
        heard = [(a, w) for (w, a, b) in talks if a + FIRST_DOA_S <= t < b]
        if heard:
            dirs = [where[w] for (_, w) in heard]
            target = circular_mean(dirs) if spread(dirs) <= FIT_DEG else where[max(heard)[1]]
        step = wrap(target - heading)
        heading += max(-TURN_DPS * STEP_S, min(TURN_DPS * STEP_S, step))
        now = [(a, w) for (w, a, b) in talks if a <= t < b]
        if not now:
            continue
        dirs = [where[w] for (_, w) in now]
        aim = circular_mean(dirs) if spread(dirs) <= FIT_DEG else where[max(now)[1]]
        centered += STEP_S * (abs(wrap(aim - heading)) <= CENTERED_DEG)
        speech += STEP_S
        instant += STEP_S * (spread(dirs) <= 2 * HALF_VIEW_DEG)
        reactive += STEP_S * all(abs(wrap(d - heading)) <= HALF_VIEW_DEG for d in dirs)
        still += STEP_S * all(abs(d) <= HALF_VIEW_DEG for d in dirs)
print(f"{sys.argv[1]}: {speech:.0f} s of speech, turns at {TURN_DPS:g}°/s; view_share: instant oracle {instant / speech:.3f}, "
      f"reactive oracle {reactive / speech:.3f}, a robot that never turns {still / speech:.3f}; "
      f"centered_share, reactive oracle {centered / speech:.3f}")
