//! Generated meetings: `avatar scenarios generate` writes scenario files from a model of
//! meetings, so the closed loop is judged on meetings nobody tuned for.
//!
//! The model, per meeting (every choice drawn from the meeting's own seed, so a file can be
//! made again from its seed alone):
//! - a room from dry to reverberant (RT60 0.2-1.0 s, SNR 5-30 dB), the robot near its middle;
//! - 1-6 people at random places round the robot, some behind it, some sitting close together
//!   (a neighbour 12-30° away), each with a voice and a face;
//! - talk as a sequence of acts separated by pauses of 2.5-6 s: monologues (one person, phrases
//!   with short breaths), exchanges (two people in quick turns, sometimes overlapping or
//!   interrupting), group talk (three or more taking turns), and side conversations (two people
//!   talking while the rest are silent);
//! - non-speech: single sounds at random times and places, and repeated bursts of one sound
//!   from one place (a device that keeps ringing), during silence and under speech;
//! - continuous noises in some meetings: a fan humming, someone typing, a vacuum cleaner going
//!   on and off, for a stretch of the meeting;
//! - in about a third of the meetings, the remote attendee speaking through the robot's
//!   loudspeaker in some of the pauses between acts, sometimes still talking when the room
//!   starts again (double talk).
//!
//! Files are plain scenario TOML with a comment saying what was drawn.

use super::room::Rng;
use std::fmt::Write as _;

const VOICES: [&str; 14] = [
    "espeak_v0",
    "espeak_v1",
    "espeak_v2",
    "espeak_v3",
    "espeak_v4",
    "espeak_v5",
    "alsa_front_center",
    "alsa_front_left",
    "alsa_rear_right",
    "alsa_side_left",
    "fd_front_center",
    "fd_front_right",
    "fd_rear_left",
    "fd_side_right",
];
const FACES: [&str; 2] = ["astronaut", "grace_hopper"];
const SOUNDS: [&str; 16] = [
    "alarm_clock_elapsed",
    "bell",
    "camera_shutter",
    "complete",
    "device_added",
    "device_removed",
    "dialog_information",
    "dialog_warning",
    "message",
    "message_new_instant",
    "phone_incoming_call",
    "phone_outgoing_busy",
    "service_login",
    "suspend_error",
    "trash_empty",
    "audio_volume_change",
];
/// How close to a wall a person may sit, metres.
const WALL_CLEARANCE_M: f64 = 0.45;

struct Draw(Rng);

impl Draw {
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.0.uniform()
    }

    fn int(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.0.uniform() * (hi - lo + 1) as f64) as usize % (hi - lo + 1)
    }

    fn chance(&mut self, p: f64) -> bool {
        self.0.uniform() < p
    }

    fn pick<'a>(&mut self, from: &[&'a str]) -> &'a str {
        from[self.int(0, from.len() - 1)]
    }
}

struct Person {
    name: String,
    azimuth_deg: f64,
    distance_m: f64,
    voice: &'static str,
    face: &'static str,
}

struct Utterance {
    who: usize,
    start_s: f64,
    duration_s: f64,
}

impl Utterance {
    fn new(who: usize, start_s: f64, duration_s: f64) -> Self {
        Utterance {
            who,
            start_s,
            duration_s,
        }
    }
}

struct Sound {
    sound: String,
    azimuth_deg: f64,
    distance_m: f64,
    start_s: f64,
    gain_db: f64,
    /// Played again every `.0` seconds while it starts before `.1`.
    repeat: Option<(f64, f64)>,
}

/// The remote attendee's voice through the loudspeaker, its volume, and its turns (start and
/// length, seconds).
struct RemoteTalk {
    voice: &'static str,
    gain_db: f64,
    turns: Vec<(f64, f64)>,
}

const NAMES: [&str; 6] = ["ana", "ben", "cara", "dan", "eve", "finn"];

/// How far from the robot a wall is along `azimuth_deg`.
fn to_wall(size: [f64; 3], robot: [f64; 2], azimuth_deg: f64) -> f64 {
    let (s, c) = azimuth_deg.to_radians().sin_cos();
    let along = |p: f64, d: f64, side: f64| {
        if d > 1e-9 {
            (side - p) / d
        } else if d < -1e-9 {
            -p / d
        } else {
            f64::INFINITY
        }
    };
    along(robot[0], c, size[0]).min(along(robot[1], s, size[1]))
}

/// A place for a sound: anywhere round the robot, short of the wall.
fn place(d: &mut Draw, size: [f64; 3], robot: [f64; 2]) -> (f64, f64) {
    let azimuth = d.range(0.0, 360.0);
    let room_for = to_wall(size, robot, azimuth) - WALL_CLEARANCE_M;
    (azimuth, d.range(0.8, room_for.clamp(0.9, 3.0)))
}

/// A continuous noise for a stretch of the meeting, in some meetings. The synthesised sounds'
/// seeds lie past the hearing corpus's (sim::sounds), so no meeting replays a corpus sound.
fn continuous_noise(d: &mut Draw, size: [f64; 3], robot: [f64; 2], duration: f64) -> Option<Sound> {
    if !d.chance(0.35) {
        return None;
    }
    let (azimuth_deg, distance_m) = place(d, size, robot);
    let start_s = d.range(0.0, duration / 2.0);
    // A fan is quieter than a voice, typing about as loud, a vacuum cleaner louder; the
    // repeats of a fan's and of typing's recordings (4 s and 3 s, faded) join into one sound.
    let (kind, repeat_s, gain_db) = match d.int(0, 2) {
        0 => ("fan_hum", 3.8, d.range(-20.0, -12.0)),
        1 => ("keyboard", 3.0, d.range(-8.0, -2.0)),
        _ => ("pink_burst", d.range(1.8, 3.0), d.range(-6.0, 0.0)),
    };
    let until_s = (start_s + d.range(8.0, 20.0)).min(duration);
    Some(Sound {
        sound: format!("synth-{kind}-{}", d.int(10, 99)),
        azimuth_deg,
        distance_m,
        start_s,
        gain_db,
        repeat: Some((repeat_s, until_s)),
    })
}

/// The remote attendee of half the meetings: it speaks in some of the pauses of at least
/// `GAP_S` between the room's talk (the first one before anyone speaks), each time for at
/// least 1 s (so about a third of all meetings hear it), from a voice nobody in the room has,
/// at a loudspeaker volume set once (0 dB is a telepresence robot's usual level). Now and then
/// it is still talking when the room starts again.
fn remote_talk(
    d: &mut Draw,
    talk: &[Utterance],
    duration: f64,
    voices: &[&'static str],
) -> Option<RemoteTalk> {
    if !d.chance(0.5) {
        return None;
    }
    let voice = d.pick(voices);
    let gain_db = d.range(-6.0, 0.0);
    let mut pauses = Vec::new();
    let mut busy_until = 0.0f64;
    for u in talk {
        if u.start_s - busy_until >= crate::eval::metrics::GAP_S {
            pauses.push((busy_until, u.start_s));
        }
        busy_until = busy_until.max(u.start_s + u.duration_s);
    }
    pauses.push((busy_until, duration));
    let mut turns = Vec::new();
    for (from, to) in pauses {
        if !d.chance(0.5) {
            continue;
        }
        let start = from + d.range(0.3, 0.8);
        let end = if to < duration && d.chance(0.3) {
            to + d.range(0.5, 2.0)
        } else {
            to - d.range(0.3, 0.8)
        }
        .min(duration - 0.5);
        if end - start >= 1.0 {
            turns.push((start, end - start));
        }
    }
    (!turns.is_empty()).then_some(RemoteTalk {
        voice,
        gain_db,
        turns,
    })
}

/// One meeting's scenario file.
pub fn meeting(index: usize, seed: u64) -> String {
    let mut d = Draw(Rng::new(seed ^ 0x6D65_6574_696E_6700));
    let size = [d.range(4.5, 8.0), d.range(4.0, 7.0), d.range(2.6, 3.2)];
    let robot = [
        size[0] / 2.0 + d.range(-0.5, 0.5),
        size[1] / 2.0 + d.range(-0.5, 0.5),
    ];
    let rt60 = d.range(0.2, 1.0);
    let snr = d.range(5.0, 30.0);
    let heading = d.range(0.0, 360.0);
    let count = d.int(1, 6);
    let mut people: Vec<Person> = Vec::new();
    let mut voices: Vec<&str> = VOICES.to_vec();
    while people.len() < count {
        // Some sit next to someone already placed; others anywhere (behind the robot included).
        let azimuth = match people.last() {
            Some(p) if d.chance(0.35) => {
                p.azimuth_deg + d.range(12.0, 30.0) * if d.chance(0.5) { 1.0 } else { -1.0 }
            }
            _ => d.range(0.0, 360.0),
        }
        .rem_euclid(360.0);
        if people
            .iter()
            .any(|p| crate::angles::wrap_delta(p.azimuth_deg, azimuth).abs() < 10.0)
        {
            continue;
        }
        let room_for = to_wall(size, robot, azimuth) - WALL_CLEARANCE_M;
        if room_for < 0.9 {
            continue;
        }
        let voice_at = d.int(0, voices.len() - 1);
        people.push(Person {
            name: NAMES[people.len()].to_string(),
            azimuth_deg: azimuth,
            distance_m: d.range(0.9, room_for.min(2.6)),
            voice: voices.remove(voice_at),
            face: FACES[people.len() % FACES.len()],
        });
    }

    let mut talk: Vec<Utterance> = Vec::new();
    let mut acts: Vec<String> = Vec::new();
    let mut t = d.range(1.0, 3.0);
    let length = d.range(20.0, 35.0);
    while t < length - 3.0 {
        let kind = match count {
            1 => 0,
            2 => [0, 1, 1, 3][d.int(0, 3)],
            _ => d.int(0, 3),
        };
        let end = match kind {
            0 => {
                // Monologue: phrases with breaths between them.
                let who = d.int(0, count - 1);
                acts.push(format!("{} alone", people[who].name));
                let mut at = t;
                for _ in 0..d.int(1, 3) {
                    let len = d.range(1.5, 5.0);
                    talk.push(Utterance::new(who, at, len));
                    at += len + d.range(0.2, 0.7);
                }
                at
            }
            1 | 3 => {
                // An exchange (or a side conversation of two while the others keep quiet):
                // quick turns, sometimes overlapping (an interruption).
                let a = d.int(0, count - 1);
                let mut b = d.int(0, count - 1);
                while b == a {
                    b = d.int(0, count - 1);
                }
                acts.push(format!(
                    "{} {} and {}",
                    if kind == 1 {
                        "exchange of"
                    } else {
                        "side talk of"
                    },
                    people[a].name,
                    people[b].name
                ));
                let mut at = t;
                let mut who = a;
                for _ in 0..d.int(2, 5) {
                    let len = d.range(1.0, 4.0);
                    talk.push(Utterance::new(who, at, len));
                    at += len
                        + if d.chance(0.25) {
                            -d.range(0.2, 0.8).min(len / 2.0)
                        } else {
                            d.range(0.2, 1.5)
                        };
                    who = if who == a { b } else { a };
                }
                at
            }
            _ => {
                // Group talk: several people in turn.
                acts.push("group talk".into());
                let mut at = t;
                let mut last = usize::MAX;
                for _ in 0..d.int(3, 6) {
                    let mut who = d.int(0, count - 1);
                    while who == last {
                        who = d.int(0, count - 1);
                    }
                    last = who;
                    let len = d.range(1.0, 3.5);
                    talk.push(Utterance::new(who, at, len));
                    at += len + d.range(0.1, 1.2);
                }
                at
            }
        };
        t = end + d.range(2.5, 6.0);
    }
    let duration = talk
        .iter()
        .map(|u| u.start_s + u.duration_s)
        .fold(length, f64::max)
        + 2.0;

    let mut sounds: Vec<Sound> = Vec::new();
    for _ in 0..d.int(0, 3) {
        let (azimuth, distance) = place(&mut d, size, robot);
        sounds.push(Sound {
            sound: d.pick(&SOUNDS).to_string(),
            azimuth_deg: azimuth,
            distance_m: distance,
            start_s: d.range(0.5, duration - 2.0),
            gain_db: d.range(-6.0, 3.0),
            repeat: None,
        });
    }
    if d.chance(0.4) {
        // A device that keeps sounding from one place.
        let (azimuth, distance) = place(&mut d, size, robot);
        let sound = d.pick(&SOUNDS);
        let mut at = d.range(1.0, duration / 2.0);
        for _ in 0..d.int(3, 6) {
            if at > duration - 2.0 {
                break;
            }
            sounds.push(Sound {
                sound: sound.to_string(),
                azimuth_deg: azimuth,
                distance_m: distance,
                start_s: at,
                gain_db: -3.0,
                repeat: None,
            });
            at += d.range(1.5, 3.0);
        }
    }
    // The continuous noise and the remote attendee draw from streams of their own, so that
    // either can change without redrawing the rest of the meeting.
    let continuous = continuous_noise(
        &mut Draw(Rng::new(seed ^ 0x6E6F_6973_6500)),
        size,
        robot,
        duration,
    );
    let continuous_note = continuous.as_ref().map(|c| {
        format!(
            "# A continuous noise: {} from {:.0}°, {:.1}-{:.1} s.",
            c.sound,
            c.azimuth_deg,
            c.start_s,
            c.repeat.map_or(c.start_s, |(_, until)| until)
        )
    });
    sounds.extend(continuous);
    talk.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    let remote = remote_talk(
        &mut Draw(Rng::new(seed ^ 0x7265_6D6F_7465)),
        &talk,
        duration,
        &voices,
    );

    let name = format!("generated_{index:04}");
    let mut f = String::new();
    let _ = writeln!(
        f,
        "# Generated by `avatar scenarios generate` (seed {seed}): {} people, RT60 {rt60:.2} s, SNR {snr:.0} dB.",
        count
    );
    let _ = writeln!(f, "# Acts: {}.", acts.join("; "));
    if let Some(note) = &continuous_note {
        let _ = writeln!(f, "{note}");
    }
    if let Some(r) = &remote {
        let _ = writeln!(
            f,
            "# The remote attendee speaks {} times through the robot ({}, {:.1} dB).",
            r.turns.len(),
            r.voice,
            r.gain_db
        );
    }
    let _ = writeln!(
        f,
        "name = \"{name}\"\nduration_s = {duration:.2}\nseed = {seed}\n"
    );
    let _ = writeln!(
        f,
        "[room]\nsize_m = [{:.2}, {:.2}, {:.2}]\nrt60_s = {rt60:.2}\nsnr_db = {snr:.1}\n",
        size[0], size[1], size[2]
    );
    let _ = writeln!(
        f,
        "[robot]\nposition_m = [{:.2}, {:.2}]\nheading_deg = {heading:.1}\n",
        robot[0], robot[1]
    );
    for p in &people {
        let _ = writeln!(
            f,
            "[[person]]\nname = \"{}\"\nazimuth_deg = {:.1}\ndistance_m = {:.2}\nvoice = \"{}\"\nface = \"{}\"\n",
            p.name, p.azimuth_deg, p.distance_m, p.voice, p.face
        );
    }
    for u in &talk {
        let _ = writeln!(
            f,
            "[[utterance]]\nwho = \"{}\"\nstart_s = {:.2}\nduration_s = {:.2}\n",
            people[u.who].name, u.start_s, u.duration_s
        );
    }
    sounds.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    for s in &sounds {
        let _ = writeln!(
            f,
            "[[noise]]\nsound = \"{}\"\nazimuth_deg = {:.1}\ndistance_m = {:.2}\nstart_s = {:.2}\ngain_db = {:.1}",
            s.sound, s.azimuth_deg, s.distance_m, s.start_s, s.gain_db
        );
        if let Some((repeat_s, until_s)) = s.repeat {
            let _ = writeln!(f, "repeat_s = {repeat_s:.2}\nuntil_s = {until_s:.2}");
        }
        f.push('\n');
    }
    if let Some(r) = &remote {
        for &(start_s, duration_s) in &r.turns {
            let _ = writeln!(
                f,
                "[[remote_utterance]]\nvoice = \"{}\"\nstart_s = {start_s:.2}\nduration_s = {duration_s:.2}\ngain_db = {:.1}\n",
                r.voice, r.gain_db
            );
        }
    }
    f
}

/// `count` meetings from `seed`: meeting i's own seed is drawn from it, so the set is fixed by
/// the one number.
pub fn meetings(count: usize, seed: u64) -> Vec<(String, String)> {
    let mut seeds = Rng::new(seed);
    (0..count)
        .map(|i| {
            let text = meeting(i, seeds.next_u64() >> 16);
            (format!("generated_{i:04}.toml"), text)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::diag::SourceText;
    use crate::sim::scenario::Scenario;

    #[test]
    fn generated_meetings_are_valid_scenarios_with_the_variety_asked_for() {
        let all = meetings(60, 7);
        let mut people = std::collections::BTreeSet::new();
        let (mut behind, mut close, mut overlaps, mut noises) = (0, 0, 0, 0);
        let (mut continuous, mut remote, mut double_talk) = (0, 0, 0);
        for (name, text) in &all {
            let s = Scenario::parse(&SourceText::new(name, text))
                .unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
            people.insert(s.people.len());
            assert!((0.2..=1.0).contains(&s.rt60_s), "{name}");
            assert!((5.0..=30.0).contains(&s.snr_db), "{name}");
            assert!(!s.utterances.is_empty(), "{name}");
            let dirs: Vec<f64> = s
                .people
                .iter()
                .map(|p| s.room_azimuth(p.azimuth_deg))
                .collect();
            behind += dirs
                .iter()
                .filter(|d| crate::angles::wrap_delta(**d, 0.0).abs() > 90.0)
                .count();
            close += dirs
                .iter()
                .enumerate()
                .flat_map(|(i, a)| {
                    dirs[i + 1..]
                        .iter()
                        .map(move |b| crate::angles::wrap_delta(*a, *b).abs())
                })
                .filter(|gap| *gap < 30.0)
                .count();
            let mut u = s.utterances.clone();
            u.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
            overlaps += u
                .windows(2)
                .filter(|w| w[1].start_s < w[0].start_s + w[0].duration_s && w[0].who != w[1].who)
                .count();
            noises += s.noises.len();
            continuous += s.noises.iter().filter(|n| n.repeat_s.is_some()).count();
            remote += usize::from(!s.remote_utterances.is_empty());
            double_talk += s
                .remote_utterances
                .iter()
                .filter(|r| {
                    u.iter().any(|l| {
                        l.start_s < r.start_s + r.duration_s && r.start_s < l.start_s + l.duration_s
                    })
                })
                .count();
        }
        assert_eq!(people, (1..=6).collect(), "every group size from 1 to 6");
        assert!(behind > 0 && close > 0 && overlaps > 0 && noises > 0);
        assert!(continuous > 0 && remote > 0 && double_talk > 0);
        assert_eq!(meetings(3, 7), all[..3].to_vec(), "the seed fixes the set");
    }
}
