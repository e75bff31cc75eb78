//! Scenario files: a scripted meeting with ground truth (`fixtures/scenarios/*.toml`).
//!
//! ```toml
//! name = "lone speaker"
//! duration_s = 20.0
//! seed = 1
//!
//! [room]
//! size_m = [6.0, 5.0, 3.0]
//! rt60_s = 0.4
//! snr_db = 25.0            # speech at the array over diffuse room noise
//!
//! [robot]
//! position_m = [3.0, 2.5]  # where the robot stands (it only turns)
//! heading_deg = 0.0        # its start heading, scenario frame
//! speaker_offset_m = [-0.12, 0.0, -0.1]  # its loudspeaker, robot frame from the array's
//!                                        # center (this default: behind it, lower)
//!
//! [[person]]
//! name = "ana"
//! azimuth_deg = 60.0       # scenario frame, seen from the robot
//! distance_m = 1.5
//! voice = "espeak_v1"      # clips fixtures/cache/speech/<voice>*.wav
//! face = "astronaut"       # fixtures/cache/faces/<face>.*
//!
//! [[utterance]]
//! who = "ana"
//! start_s = 2.0
//! duration_s = 3.0
//!
//! [[noise]]
//! sound = "phone_incoming_call"   # fixtures/cache/noise/<sound>.wav, or corpus/<name> (a
//! azimuth_deg = 200.0             # recording of fixtures/cache/corpus/nonspeech), or
//! distance_m = 2.0                # synth-<kind>-<seed> (sim::sounds)
//! start_s = 10.0
//! repeat_s = 2.5                  # optional: again every 2.5 s from start_s ...
//! until_s = 18.0                  # ... until here (default: the end)
//!
//! [[remote_utterance]]            # the remote attendee, through the robot's loudspeaker
//! voice = "espeak_v2"
//! start_s = 12.0
//! duration_s = 4.0
//! gain_db = 0.0                   # optional: 0 is a telepresence robot's usual level
//! ```
//!
//! The scenario frame is fixed to the room; the robot's room frame (docs/design.md section 1) is it
//! minus the start heading. Errors are reported like pipeline-file errors, file:line:column.

use crate::pipeline::diag::{Diagnostic, Diagnostics, SourceText, did_you_mean};
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: Option<String>,
    duration_s: Spanned<f64>,
    #[serde(default)]
    seed: u64,
    room: RoomSection,
    robot: RobotSection,
    #[serde(default)]
    person: Vec<Spanned<PersonSection>>,
    #[serde(default)]
    utterance: Vec<Spanned<UtteranceSection>>,
    #[serde(default)]
    noise: Vec<Spanned<NoiseSection>>,
    #[serde(default)]
    remote_utterance: Vec<Spanned<RemoteUtteranceSection>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RoomSection {
    size_m: Spanned<[f64; 3]>,
    rt60_s: Spanned<f64>,
    #[serde(default = "default_snr")]
    snr_db: f64,
}

fn default_snr() -> f64 {
    25.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotSection {
    position_m: Spanned<[f64; 2]>,
    #[serde(default)]
    heading_deg: f64,
    #[serde(default = "default_speaker_offset")]
    speaker_offset_m: Spanned<[f64; 3]>,
}

/// Behind the array and below it, as on a robot whose screen faces the meeting.
fn default_speaker_offset() -> Spanned<[f64; 3]> {
    Spanned::new(0..0, DEFAULT_SPEAKER_OFFSET_M)
}

pub const DEFAULT_SPEAKER_OFFSET_M: [f64; 3] = [-0.12, 0.0, -0.1];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RemoteUtteranceSection {
    voice: Spanned<String>,
    start_s: Spanned<f64>,
    duration_s: Spanned<f64>,
    #[serde(default = "default_gain")]
    gain_db: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PersonSection {
    name: Spanned<String>,
    azimuth_deg: f64,
    distance_m: Spanned<f64>,
    voice: Spanned<String>,
    face: Option<Spanned<String>>,
    /// Head sway amplitude, degrees of bearing (optional head motion).
    #[serde(default)]
    sway_deg: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct UtteranceSection {
    who: Spanned<String>,
    start_s: Spanned<f64>,
    duration_s: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseSection {
    sound: Spanned<String>,
    azimuth_deg: f64,
    distance_m: Spanned<f64>,
    start_s: Spanned<f64>,
    #[serde(default = "default_gain")]
    gain_db: f64,
    repeat_s: Option<Spanned<f64>>,
    until_s: Option<Spanned<f64>>,
}

fn default_gain() -> f64 {
    0.0
}

#[derive(Clone, Debug, PartialEq)]
pub struct Person {
    pub name: String,
    /// Scenario frame.
    pub azimuth_deg: f64,
    pub distance_m: f64,
    pub voice: String,
    pub face: Option<String>,
    pub sway_deg: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Utterance {
    /// Index into `people`.
    pub who: usize,
    pub start_s: f64,
    pub duration_s: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    pub sound: String,
    pub azimuth_deg: f64,
    pub distance_m: f64,
    pub start_s: f64,
    pub gain_db: f64,
    /// Played again every `repeat_s` from `start_s` while it starts before `until_s`.
    pub repeat_s: Option<f64>,
    pub until_s: f64,
}

impl Noise {
    /// When each play of the sound starts.
    pub fn starts(&self) -> impl Iterator<Item = f64> + '_ {
        std::iter::successors(Some(self.start_s), |t| self.repeat_s.map(|r| t + r))
            .take_while(|t| *t < self.until_s)
    }
}

/// The remote attendee speaking through the robot's loudspeaker.
#[derive(Clone, Debug, PartialEq)]
pub struct RemoteUtterance {
    pub voice: String,
    pub start_s: f64,
    pub duration_s: f64,
    pub gain_db: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub duration_s: f64,
    pub seed: u64,
    pub room_size_m: [f64; 3],
    pub rt60_s: f64,
    pub snr_db: f64,
    pub robot_position_m: [f64; 2],
    /// The robot's heading at the start, scenario frame: the room frame's 0°.
    pub start_heading_deg: f64,
    /// The loudspeaker's place, robot frame, from the array's center: it turns with the robot.
    pub speaker_offset_m: [f64; 3],
    pub people: Vec<Person>,
    pub utterances: Vec<Utterance>,
    pub noises: Vec<Noise>,
    pub remote_utterances: Vec<RemoteUtterance>,
}

impl Scenario {
    pub fn load(path: &Path) -> Result<Scenario, Diagnostics> {
        let source = SourceText::read(path)?;
        Scenario::parse(&source)
    }

    pub fn parse(source: &SourceText) -> Result<Scenario, Diagnostics> {
        let f: File = toml::from_str(&source.text).map_err(|e| {
            let message = e.message().trim().to_string();
            match e.span() {
                Some(s) => Diagnostics::from(source.error(s, message)),
                None => Diagnostics::from(Diagnostic::whole_file(&source.path, message)),
            }
        })?;
        let mut errors = Vec::new();
        let mut err = |span: std::ops::Range<usize>, m: String| errors.push(source.error(span, m));
        let duration = *f.duration_s.get_ref();
        if !(duration > 0.0 && duration <= 3600.0) {
            err(
                f.duration_s.span(),
                format!("duration_s = {duration}: expected more than 0 and at most 3600 seconds"),
            );
        }
        let size = *f.room.size_m.get_ref();
        if size.iter().any(|&d| !(1.0..=50.0).contains(&d)) {
            err(
                f.room.size_m.span(),
                "room size_m: each side must be 1 to 50 m".into(),
            );
        }
        let rt60 = *f.room.rt60_s.get_ref();
        if !(0.1..=2.0).contains(&rt60) {
            err(
                f.room.rt60_s.span(),
                format!("rt60_s = {rt60}: expected 0.1 to 2.0 seconds"),
            );
        }
        let pos = *f.robot.position_m.get_ref();
        let inside = |x: f64, y: f64| x > 0.3 && y > 0.3 && x < size[0] - 0.3 && y < size[1] - 0.3;
        if !inside(pos[0], pos[1]) {
            err(
                f.robot.position_m.span(),
                format!("robot position_m {pos:?} is not inside the room (0.3 m from the walls)"),
            );
        }
        let cache = crate::fixtures::cache_dir();
        let mut people: Vec<Person> = Vec::new();
        for p in &f.person {
            let s = p.get_ref();
            if people.iter().any(|q| &q.name == s.name.get_ref()) {
                err(
                    s.name.span(),
                    format!("person \"{}\" is declared twice", s.name.get_ref()),
                );
            }
            let d = *s.distance_m.get_ref();
            let a = s.azimuth_deg.to_radians();
            let (x, y) = (pos[0] + d * a.cos(), pos[1] + d * a.sin());
            if !(0.3..=10.0).contains(&d) || !inside(x, y) {
                err(
                    s.distance_m.span(),
                    format!(
                        "person \"{}\" at {d} m, {}° is outside the room",
                        s.name.get_ref(),
                        s.azimuth_deg
                    ),
                );
            }
            if let Some(m) = missing_voice(&cache, s.voice.get_ref()) {
                err(s.voice.span(), m);
            }
            if let Some(face) = s
                .face
                .as_ref()
                .filter(|f| crate::fixtures::face_image(f.get_ref()).is_err())
            {
                {
                    err(
                        face.span(),
                        format!(
                            "no face image fixtures/cache/faces/{}.* (run scripts/fetch-fixtures.sh)",
                            face.get_ref()
                        ),
                    );
                }
            }
            people.push(Person {
                name: s.name.get_ref().clone(),
                azimuth_deg: s.azimuth_deg.rem_euclid(360.0),
                distance_m: d,
                voice: s.voice.get_ref().clone(),
                face: s.face.as_ref().map(|x| x.get_ref().clone()),
                sway_deg: s.sway_deg,
            });
        }
        let mut utterances = Vec::new();
        for u in &f.utterance {
            let s = u.get_ref();
            let Some(who) = people.iter().position(|p| &p.name == s.who.get_ref()) else {
                let hint = did_you_mean(s.who.get_ref(), people.iter().map(|p| p.name.as_str()));
                let d = source.error(
                    s.who.span(),
                    format!("utterance by unknown person \"{}\"", s.who.get_ref()),
                );
                errors.push(d.with_optional_hint(hint));
                continue;
            };
            let (start, dur) = (*s.start_s.get_ref(), *s.duration_s.get_ref());
            errors.extend(check_utterance_span(
                source,
                &s.start_s,
                &s.duration_s,
                duration,
            ));
            utterances.push(Utterance {
                who,
                start_s: start,
                duration_s: dur,
            });
        }
        let mut noises = Vec::new();
        for n in &f.noise {
            let s = n.get_ref();
            if let Err(e) = crate::sim::sounds::find(s.sound.get_ref()) {
                errors.push(source.error(s.sound.span(), e));
            }
            let repeat = s.repeat_s.as_ref().map(|r| (*r.get_ref(), r.span()));
            if let Some((r, span)) = &repeat
                && !(*r >= 0.1 && r.is_finite())
            {
                errors.push(source.error(
                    span.clone(),
                    format!("repeat_s = {r}: expected at least 0.1 seconds"),
                ));
            }
            let until = s.until_s.as_ref().map_or(duration, |u| *u.get_ref());
            if let Some(u) = &s.until_s
                && !(until > *s.start_s.get_ref() && until <= duration)
            {
                errors.push(source.error(
                    u.span(),
                    format!("until_s = {until}: expected after start_s and at most duration_s ({duration})"),
                ));
            }
            let start = *s.start_s.get_ref();
            if !(start >= 0.0 && start < duration) {
                errors.push(source.error(
                    s.start_s.span(),
                    format!("start_s = {start}: expected 0 to duration_s ({duration})"),
                ));
            }
            noises.push(Noise {
                sound: s.sound.get_ref().clone(),
                azimuth_deg: s.azimuth_deg.rem_euclid(360.0),
                distance_m: *s.distance_m.get_ref(),
                start_s: start,
                gain_db: s.gain_db,
                repeat_s: repeat.map(|(r, _)| r),
                until_s: until,
            });
        }
        let offset = *f.robot.speaker_offset_m.get_ref();
        if offset.iter().any(|c| !(-0.5..=0.5).contains(c)) || offset.iter().all(|c| *c == 0.0) {
            errors.push(source.error(
                f.robot.speaker_offset_m.span(),
                format!(
                    "speaker_offset_m = {offset:?}: expected a place on the robot, within 0.5 m of \
                     the array's center and not at it"
                ),
            ));
        }
        let mut remote_utterances = Vec::new();
        for u in &f.remote_utterance {
            let s = u.get_ref();
            if let Some(m) = missing_voice(&cache, s.voice.get_ref()) {
                errors.push(source.error(s.voice.span(), m));
            }
            let (start, dur) = (*s.start_s.get_ref(), *s.duration_s.get_ref());
            errors.extend(check_utterance_span(
                source,
                &s.start_s,
                &s.duration_s,
                duration,
            ));
            remote_utterances.push(RemoteUtterance {
                voice: s.voice.get_ref().clone(),
                start_s: start,
                duration_s: dur,
                gain_db: s.gain_db,
            });
        }
        if !errors.is_empty() {
            errors.sort_by_key(|d| d.position);
            return Err(Diagnostics(errors));
        }
        Ok(Scenario {
            name: f.name.unwrap_or_else(|| {
                source
                    .path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            }),
            duration_s: duration,
            seed: f.seed,
            room_size_m: size,
            rt60_s: rt60,
            snr_db: f.room.snr_db,
            robot_position_m: pos,
            start_heading_deg: f.robot.heading_deg,
            speaker_offset_m: offset,
            people,
            utterances,
            noises,
            remote_utterances,
        })
    }

    /// A person's direction in the robot's room frame.
    pub fn room_azimuth(&self, azimuth_deg: f64) -> f64 {
        crate::angles::wrap_360(azimuth_deg - self.start_heading_deg)
    }
}

/// An utterance must start and end inside the meeting.
fn check_utterance_span(
    source: &SourceText,
    start_s: &Spanned<f64>,
    duration_s: &Spanned<f64>,
    meeting_s: f64,
) -> Vec<Diagnostic> {
    let (start, dur) = (*start_s.get_ref(), *duration_s.get_ref());
    let mut errors = Vec::new();
    if !(start >= 0.0 && start < meeting_s) {
        errors.push(source.error(
            start_s.span(),
            format!("start_s = {start}: expected 0 to duration_s ({meeting_s})"),
        ));
    }
    if !(dur > 0.0 && start + dur <= meeting_s) {
        errors.push(source.error(
            duration_s.span(),
            format!("duration_s = {dur}: the utterance must end by duration_s ({meeting_s})"),
        ));
    }
    errors
}

/// Why a voice cannot be played, if it cannot.
fn missing_voice(cache: &Path, voice: &str) -> Option<String> {
    let exists = std::fs::read_dir(cache.join("speech"))
        .map(|d| {
            d.filter_map(Result::ok)
                .any(|e| e.file_name().to_string_lossy().starts_with(voice))
        })
        .unwrap_or(false);
    (!exists).then(|| {
        format!(
            "no speech clips fixtures/cache/speech/{voice}*.wav (run scripts/fetch-fixtures.sh)"
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "duration_s = 20.0\n[room]\nsize_m = [6.0, 5.0, 3.0]\nrt60_s = 0.4\n[robot]\nposition_m = [3.0, 2.5]\n";

    fn parse(noise: &str) -> Result<Scenario, Diagnostics> {
        let text = format!("{HEAD}[[noise]]\nazimuth_deg = 90.0\ndistance_m = 1.5\n{noise}");
        Scenario::parse(&SourceText::new("s.toml", text))
    }

    #[test]
    fn a_noise_repeats_from_its_start_until_its_end() {
        let s =
            parse("sound = \"synth-pink_burst-1\"\nstart_s = 2.0\nrepeat_s = 2.5\nuntil_s = 9.0\n")
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.noises[0].repeat_s, Some(2.5));
        assert_eq!(s.noises[0].until_s, 9.0);
        let once = parse("sound = \"synth-pink_burst-1\"\nstart_s = 2.0\n").unwrap();
        assert_eq!(
            (once.noises[0].repeat_s, once.noises[0].until_s),
            (None, 20.0)
        );
    }

    #[test]
    fn an_unknown_sound_or_a_bad_repeat_is_an_error_at_its_place() {
        let e =
            parse("sound = \"synth-vacuum-1\"\nstart_s = 2.0\nrepeat_s = 0.0\nuntil_s = 30.0\n")
                .unwrap_err()
                .to_string();
        assert!(
            e.contains("s.toml:10:9") && e.contains("no synthesised sound"),
            "{e}"
        );
        assert!(
            e.contains("s.toml:12:12") && e.contains("repeat_s = 0"),
            "{e}"
        );
        assert!(
            e.contains("s.toml:13:11") && e.contains("until_s = 30"),
            "{e}"
        );
        let e = parse("sound = \"corpus/no-such-sound\"\nstart_s = 2.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("corpus/nonspeech/no-such-sound.wav"), "{e}");
    }
}
