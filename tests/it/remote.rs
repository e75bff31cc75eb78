//! The remote attendee's station over real HTTP and WebSocket, in a simulated meeting: nothing
//! without the token, a look turns the simulated base there, hold and privacy silence
//! autonomy, the control routes are capped and rate-limited, and the event stream carries the
//! log's lines. Ground truth is what the test asked and the base's own heading.
//!
//! The meeting runs on simulated time, which moves only while the test polls the controller:
//! requests are made between polls, so the robot is where the test left it when it asks.

use crate::support::{Run, simulated_beside_others};
use avatar::actors::REGISTRY;
use avatar::audio::geometry::ArrayGeometry;
use avatar::eval::metrics::score;
use avatar::messages::events::{Event, EventKind};
use avatar::messages::{TurnReason, TurnSource};
use avatar::pipeline::SourceText;
use avatar::pipeline::spec::parse_fault_arg;
use avatar::runtime::simtime::Pace;
use avatar::sim::{scenario::Scenario, world::World};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

const TOKEN: &str = "test-token-0123456789abcdef";
/// The TURN server every test station names, with coturn's shared secret.
const TURN_SECRET: &str = "test-turn-secret";

struct Station {
    run: Run,
    _world: Arc<World>,
    scenario: Scenario,
    base_url: String,
    _dir: tempfile::TempDir,
}

/// `pipelines/meeting.toml` with its station reading the test's token, in `scenario`, driven
/// until the station listens.
fn start(scenario: &str) -> Station {
    start_with_faults(scenario, &[])
}

/// As [`start`], with faults injected (`avatar run --fault` syntax).
fn start_with_faults(scenario: &str, faults: &[&str]) -> Station {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, format!("{TOKEN}\n")).unwrap();
    let text = std::fs::read_to_string(root.join("pipelines/meeting.toml")).unwrap();
    let bind = r#"bind = "127.0.0.1:0""#;
    assert!(
        text.contains(bind),
        "meeting.toml's station no longer says {bind}"
    );
    let text = text.replacen(
        bind,
        &format!(
            "{bind}\ntoken_file = {:?}\nice_servers = [{{ urls = [\"turn:turn.example.org:3478\"], secret = {TURN_SECRET:?}, ttl_s = 600 }}]",
            token_file.display().to_string()
        ),
        1,
    );
    let spec = REGISTRY
        .parse(&SourceText::new(root.join("pipelines/meeting.toml"), &text))
        .unwrap_or_else(|e| panic!("{e}"));
    let scenario = Scenario::load(&root.join("fixtures/scenarios").join(scenario)).unwrap();
    let geometry = ArrayGeometry::preset("respeaker4").unwrap();
    let world = Arc::new(World::build(scenario.clone(), &geometry, Pace::Max).unwrap());
    let faults = faults.iter().map(|f| parse_fault_arg(f).unwrap()).collect();
    let mut run = Run::start_in(spec, faults, world.env());
    run.drive(
        Duration::from_secs(60),
        |_, _| {},
        |ev| listening(ev).is_some(),
    );
    let address = listening(&run.events).expect("the station never listened");
    Station {
        run,
        _world: world,
        scenario,
        base_url: format!("http://{address}"),
        _dir: dir,
    }
}

fn listening(events: &[Event]) -> Option<String> {
    events.iter().find_map(|e| match &e.kind {
        EventKind::RemoteListening { address, tls } => {
            assert!(!tls, "TLS on loopback without being asked");
            Some(address.clone())
        }
        _ => None,
    })
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(10)))
        .build()
        .into()
}

impl Station {
    fn get(&self, path: &str, token: Option<&str>) -> (u16, String) {
        let mut req = agent().get(format!("{}{path}", self.base_url));
        if let Some(t) = token {
            req = req.header("Authorization", format!("Bearer {t}"));
        }
        let mut r = req.call().unwrap();
        let status = r.status().as_u16();
        (status, r.body_mut().read_to_string().unwrap_or_default())
    }

    fn post(&self, path: &str, token: Option<&str>, body: Option<&str>) -> (u16, String) {
        let mut req = agent().post(format!("{}{path}", self.base_url));
        if let Some(t) = token {
            req = req.header("Authorization", format!("Bearer {t}"));
        }
        let mut r = match body {
            Some(b) => req.content_type("application/json").send(b).unwrap(),
            None => req.send_empty().unwrap(),
        };
        let status = r.status().as_u16();
        (status, r.body_mut().read_to_string().unwrap_or_default())
    }

    fn state(&self) -> serde_json::Value {
        let (status, body) = self.get("/api/state", Some(TOKEN));
        assert_eq!(status, 200, "{body}");
        serde_json::from_str(&body).unwrap()
    }

    /// Polls the meeting until `until` holds for the events so far.
    fn drive_until(&mut self, what: &str, until: impl Fn(&[Event]) -> bool) {
        self.run.drive(Duration::from_secs(60), |_, _| {}, &until);
        assert!(until(&self.run.events), "never happened: {what}");
    }
}

fn remote_turns(events: &[Event]) -> Vec<f64> {
    events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::TurnCommand {
                target_deg,
                reason: TurnReason::Remote,
                source: TurnSource::Remote,
            } => Some(target_deg),
            _ => None,
        })
        .collect()
}

/// The base's latest heading after the first remote turn, if it has settled (turn rate ~0).
fn settled_heading_after_remote_turn(events: &[Event]) -> Option<f64> {
    let from = events.iter().position(|e| {
        matches!(
            e.kind,
            EventKind::TurnCommand {
                source: TurnSource::Remote,
                ..
            }
        )
    })?;
    events[from..].iter().rev().find_map(|e| match e.kind {
        EventKind::Heading {
            heading_deg,
            rate_dps,
        } if e.actor == "base" && rate_dps.abs() < 0.5 && e.t > events[from].t + 0.5 => {
            Some(heading_deg)
        }
        _ => None,
    })
}

#[test]
fn every_route_answers_401_and_nothing_else_without_the_right_token() {
    let _beside = simulated_beside_others();
    let s = start("one_speaker_behind.toml");
    let gets = ["/", "/api/state", "/api/events", "/api/ice", "/nowhere"];
    let posts = [
        "/api/look",
        "/api/hold",
        "/api/auto",
        "/api/privacy",
        "/whep",
    ];
    for token in [None, Some("wrong"), Some(&TOKEN[..TOKEN.len() - 1])] {
        for path in gets {
            assert_eq!(
                s.get(path, token),
                (401, String::new()),
                "GET {path} {token:?}"
            );
        }
        for path in posts {
            let body = Some(r#"{"azimuth_deg": 10}"#);
            assert_eq!(
                s.post(path, token, body),
                (401, String::new()),
                "POST {path}"
            );
        }
    }
    // The token in the query works as the header does (a link, a WebSocket).
    let (status, page) = s.get(&format!("/?token={TOKEN}"), None);
    assert_eq!(status, 200);
    assert!(
        page.contains("<canvas id=\"polar\""),
        "not the station's page"
    );
    assert_eq!(s.get("/nowhere", Some(TOKEN)).0, 404);
    // The TURN server reaches the page with a credential made from the secret, expiring 600 s
    // from now, and without the secret.
    let (status, ice) = s.get("/api/ice", Some(TOKEN));
    assert_eq!(status, 200, "{ice}");
    assert!(!ice.contains(TURN_SECRET), "{ice}");
    let ice: serde_json::Value = serde_json::from_str(&ice).unwrap();
    let username = ice[0]["username"].as_str().unwrap();
    let expiry: u64 = username.strip_suffix(":avatar").unwrap().parse().unwrap();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    assert!(
        (now + 590..=now + 600).contains(&expiry),
        "{username} at {now}"
    );
    let (_, credential) = avatar::station::ice::turn_rest_credential(TURN_SECRET, expiry, "avatar");
    assert_eq!(ice[0]["credential"], credential.as_str());
    // WHEP takes SDP only, and says what is wrong with an offer that is not.
    let (status, why) = s.post("/whep", Some(TOKEN), Some(r#"{"sdp": 1}"#));
    assert_eq!(status, 415, "{why}");
    let mut r = agent()
        .post(format!("{}/whep", s.base_url))
        .header("Authorization", format!("Bearer {TOKEN}"))
        .content_type("application/sdp")
        .send("v=0 nonsense")
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let why = r.body_mut().read_to_string().unwrap();
    assert!(why.contains("SDP"), "{why}");
    // No turn was asked by any of it.
    assert!(remote_turns(&s.run.finish()).is_empty());
}

#[test]
fn a_remote_look_turns_the_simulated_base_there_and_autonomy_waits() {
    let _beside = simulated_beside_others();
    let mut s = start("one_speaker_behind.toml");
    // Bad bodies are refused with a reason, and change nothing.
    let (status, why) = s.post("/api/look", Some(TOKEN), Some(r#"{"azimuth": 90}"#));
    assert_eq!(status, 400);
    assert!(why.contains("azimuth_deg"), "{why}");
    let (status, _) = s.post("/api/look", Some(TOKEN), Some("{\"azimuth_deg\": 90"));
    assert_eq!(status, 400);
    let huge = format!(r#"{{"azimuth_deg": 90, "pad": "{}"}}"#, "x".repeat(4096));
    assert_eq!(s.post("/api/look", Some(TOKEN), Some(&huge)).0, 413);

    let (status, body) = s.post("/api/look", Some(TOKEN), Some(r#"{"azimuth_deg": 90}"#));
    assert_eq!(status, 202, "{body}");
    s.drive_until("the base settles after the remote turn", |ev| {
        settled_heading_after_remote_turn(ev).is_some()
    });
    assert_eq!(remote_turns(&s.run.events), vec![90.0]);
    let heading = settled_heading_after_remote_turn(&s.run.events).unwrap();
    assert!(
        (heading - 90.0).abs() <= 2.0,
        "the base stopped at {heading}°"
    );
    let state = s.state();
    assert_eq!(state["control"], "remote", "{state}");
    assert!((state["heading_deg"].as_f64().unwrap() - 90.0).abs() <= 2.0);
    // The speaker behind keeps talking, but no autonomous turn follows during the hold.
    let t_look = s.run.events.iter().rev().find_map(|e| match e.kind {
        EventKind::TurnCommand {
            source: TurnSource::Remote,
            ..
        } => Some(e.t),
        _ => None,
    });
    let t_look = t_look.unwrap();
    s.drive_until("the manual hold passes", |ev| {
        ev.last().is_some_and(|e| e.t > t_look + 9.0)
    });
    let auto_during_hold = s.run.events.iter().any(|e| {
        e.t > t_look
            && e.t < t_look + 9.9
            && matches!(
                e.kind,
                EventKind::TurnCommand {
                    source: TurnSource::Auto,
                    ..
                }
            )
    });
    assert!(!auto_during_hold, "autonomy turned during the manual hold");
    s.run.finish();
}

#[test]
fn hold_privacy_the_rate_limit_and_the_event_stream() {
    let _beside = simulated_beside_others();
    let mut s = start("one_speaker_behind.toml");
    // The event stream: a WebSocket with the token in its query.
    let address = s.base_url.trim_start_matches("http://").to_string();
    let stream = std::net::TcpStream::connect(&address).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let (mut ws, _) =
        tungstenite::client(format!("ws://{address}/api/events?token={TOKEN}"), stream).unwrap();

    assert_eq!(
        s.post("/api/privacy", Some(TOKEN), Some(r#"{"on": true}"#))
            .0,
        202
    );
    s.drive_until("privacy reaches the state model", |ev| {
        ev.iter().any(|e| matches!(&e.kind, EventKind::State { reason, .. } if reason.starts_with("privacy on")))
    });
    // Privacy withholds tracking and refuses looks, the remote's included.
    let state = s.state();
    assert_eq!(state["control"], "privacy", "{state}");
    assert!(state["faces"].as_array().unwrap().is_empty());
    assert!(state["doas"].as_array().unwrap().is_empty());
    assert_eq!(
        s.post("/api/look", Some(TOKEN), Some(r#"{"azimuth_deg": 45}"#))
            .0,
        202
    );
    s.drive_until("the refused look", |ev| {
        ev.iter().any(
            |e| matches!(&e.kind, EventKind::State { reason, .. } if reason.contains("refused")),
        )
    });
    assert!(
        !remote_turns(&s.run.events).contains(&45.0),
        "a look turned the robot during privacy"
    );
    assert_eq!(
        s.post("/api/privacy", Some(TOKEN), Some(r#"{"on": false}"#))
            .0,
        202
    );
    assert_eq!(s.post("/api/hold", Some(TOKEN), None).0, 202);
    s.drive_until("hold reaches the state model", |ev| {
        ev.iter().any(|e| matches!(&e.kind, EventKind::State { reason, .. } if reason.starts_with("remote hold")))
    });
    assert_eq!(s.state()["control"], "hold");

    // A burst beyond the limit is refused with 429; the limit is 10 at once.
    let answers: Vec<u16> = (0..14)
        .map(|_| s.post("/api/auto", Some(TOKEN), None).0)
        .collect();
    assert!(answers.contains(&429), "{answers:?}");
    assert!(
        answers.iter().filter(|&&a| a == 202).count() <= 10,
        "{answers:?}"
    );

    // The stream carried the log's lines, the decisions above among them.
    let mut names = Vec::new();
    while !names.iter().any(|n: &String| n == "state") {
        let msg = ws.read().expect("the event stream went quiet");
        if let tungstenite::Message::Text(line) = msg {
            let e: Event = serde_json::from_str(&line).expect("a line of the event log");
            names.push(e.name().to_string());
        }
    }
    s.run.finish();
}

#[test]
fn the_station_killed_then_panicked_comes_back_where_pages_know_it_and_the_meeting_goes_on() {
    let _beside = simulated_beside_others();
    let mut s = start_with_faults(
        "two_speakers_alternating.toml",
        &["kill:remote@5s", "panic:remote@12s"],
    );
    // To the end of the meeting, when the simulated microphones run out.
    let outcome = s.run.drive(Duration::from_secs(120), |_, _| {}, |_| false);
    assert!(outcome.is_some(), "the meeting did not run to its end");
    // Back after each fault, on the address it was first given (port 0 in the file), and
    // answering there.
    let addresses: Vec<String> = s
        .run
        .events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::RemoteListening { address, .. } => Some(address.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(addresses.len(), 3, "{addresses:?}");
    assert!(
        addresses.iter().all(|a| *a == addresses[0]),
        "{addresses:?}"
    );
    assert_eq!(s.get("/api/state", Some(TOKEN)).0, 200);
    // one_for_one: nobody else restarted.
    let restarted: Vec<&str> = s
        .run
        .events
        .iter()
        .filter(|e| e.name() == "restarted")
        .map(|e| e.actor.as_str())
        .collect();
    assert_eq!(restarted, vec!["remote", "remote"]);
    let scenario = s.scenario.clone();
    let events = s.run.finish();
    let m = score(&scenario, &events);
    assert_eq!(
        (m.p2_missed_turns, m.p4_misjudged, m.p5_missed_detections),
        (10.0, 10.0, 10.0),
        "{m:?}"
    );
}
