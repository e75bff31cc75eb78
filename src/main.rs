//! The `avatar` command line: glue between the library and a person at a terminal.
//!
//! Errors are one line on stderr and exit code 2 (bad input: a file, a device, an argument);
//! a run that escalates exits 3; a run that ends normally exits 0.

use avatar::actors::REGISTRY;
use avatar::pipeline::{self, FaultSpec};
use avatar::runtime::simtime::Pace;
use avatar::runtime::{Env, Outcome, RunLimits, Runtime, stats};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

/// mimalloc rather than glibc's malloc: the audio chain's dependencies allocate and free small
/// buffers every block (AEC3 a scratch for each of its FFTs), and glibc's took a fifth of
/// AEC3's time (docs/benchmarks.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "avatar",
    version,
    about = "Onboard runtime of a telepresence robot that attends meetings for you"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a pipeline file until its source ends, --duration passes, or Ctrl-C; edits to the
    /// file are applied while it runs.
    Run {
        /// Pipeline file (TOML), for example pipelines/meeting.toml.
        file: PathBuf,
        /// Stop after this many seconds (capture time, or wall time if that comes first).
        #[arg(long)]
        duration: Option<f64>,
        /// Write every lifecycle event and decision to this file, one JSON object per line.
        #[arg(long)]
        events: Option<PathBuf>,
        /// Print per-actor figures at the end: messages, CPU, handler latency, drops, restarts.
        #[arg(long)]
        stats: bool,
        /// Inject a fault: kill:ACTOR@T, panic:ACTOR@T or stall:ACTOR@T+D (seconds of capture time).
        #[arg(long = "fault", value_parser = pipeline::spec::parse_fault_arg)]
        faults: Vec<FaultSpec>,
        /// Do not watch the file for changes.
        #[arg(long)]
        no_reload: bool,
        /// Run in this simulated meeting (sources "sim" and port "sim" need one; without it, a
        /// pipeline that has them runs in the demo meeting, fixtures/scenarios/demo.toml).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Simulated seconds per wall second with --scenario, or "max" (as fast as the CPU
        /// allows).
        #[arg(long, default_value = "1", value_parser = parse_pace)]
        speed: Pace,
    },
    /// Validate a pipeline file without opening any device: exit 0, or print every error and exit 2.
    Check { file: PathBuf },
    /// Direction of arrival on a multichannel WAV recording, window by window.
    Doa {
        file: PathBuf,
        /// Array preset (channel k = mic k).
        #[arg(long, default_value = "respeaker4", conflicts_with = "mics")]
        array: String,
        /// Mic positions instead of a preset: "x,y,z;x,y,z;..." in metres, robot frame (a
        /// value may start with a minus: --mics "-0.0406,0,0;...").
        #[arg(long, allow_hyphen_values = true)]
        mics: Option<String>,
        /// Window length; windows are consecutive and start at t = 0.
        #[arg(long, default_value_t = 200)]
        window_ms: u32,
        #[arg(long, value_enum, default_value_t = MethodArg::Srp)]
        method: MethodArg,
        /// One JSON object per window: t0, t1, voice, azimuth_deg (robot frame), confidence,
        /// and sources (every talker heard, strongest first: azimuth_deg, confidence).
        #[arg(long)]
        json: bool,
    },
    /// The main job: the whole robot in a simulated meeting, with a live timeline, then the
    /// scores and a report folder (event log, metrics, a plot).
    Demo {
        #[arg(long, default_value = "fixtures/scenarios/demo.toml")]
        scenario: PathBuf,
        #[arg(long, default_value = "pipelines/meeting.toml")]
        pipeline: PathBuf,
        /// Simulated seconds per wall second, or "max" (as fast as the CPU allows).
        #[arg(long, default_value = "1", value_parser = parse_pace)]
        speed: Pace,
        /// Where the report goes.
        #[arg(long, default_value = "reports/demo")]
        report: PathBuf,
    },
    /// Run scenarios and score p1-p5 and UEI for each and overall.
    Eval {
        #[arg(required = true)]
        scenarios: Vec<PathBuf>,
        /// A pipeline to score; repeat it to compare several on the same scenarios.
        #[arg(long = "pipeline", default_value = "pipelines/meeting.toml")]
        pipelines: Vec<PathBuf>,
        /// Runs at once (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
        /// Write a summary (worst scenarios first) and each run's timeline, events and scores
        /// into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Simulated seconds per wall second, or "max" (as fast as the CPU allows).
        #[arg(long, default_value = "max", value_parser = parse_pace)]
        speed: Pace,
        /// One JSON object per scenario instead of a table.
        #[arg(long)]
        json: bool,
        /// Inject faults in every scenario (as for `run`).
        #[arg(long = "fault", value_parser = pipeline::spec::parse_fault_arg)]
        faults: Vec<FaultSpec>,
    },
    /// Scenario files: `generate` writes meetings from a model of meetings.
    Scenarios {
        #[command(subcommand)]
        what: ScenariosWhat,
    },
    /// Measure: DOA accuracy, VAD rates, CPU and latency (see README for the figures).
    Bench {
        /// Also write the figures into this markdown file (docs/benchmarks.md), replacing the
        /// bench's own section and keeping everything else.
        #[arg(long, global = true)]
        markdown: Option<PathBuf>,
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// Faces on an image, a video or a folder of images: boxes, bearings, track ids, lip activity.
    Faces {
        path: PathBuf,
        #[arg(long, value_enum, default_value_t = ModelArg::Yunet)]
        model: ModelArg,
        /// Horizontal field of view of the camera, degrees.
        #[arg(long, default_value_t = 60.0)]
        hfov: f64,
        /// One JSON object per frame instead of a summary.
        #[arg(long)]
        json: bool,
        /// Shrink each frame by this before detection (the pipeline's default; 1 = full size).
        #[arg(long, default_value_t = avatar::actors::face_detector::DEFAULT_INPUT_SCALE)]
        input_scale: f32,
        /// Write every frame with its faces drawn into this folder.
        #[arg(long)]
        annotate: Option<PathBuf>,
    },
    /// Check a Kobuki base by hand: status, turn, spin, stop.
    Base {
        /// Serial device of the base (for example /dev/kobuki), or "sim" for the simulated base.
        #[arg(long)]
        port: String,
        #[command(subcommand)]
        action: BaseAction,
    },
}

#[derive(Subcommand)]
enum ScenariosWhat {
    /// Write COUNT generated meetings (generated_0000.toml, ...) into OUT; the same seed gives
    /// the same files.
    Generate {
        #[arg(long)]
        count: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// The audio chain on simulated rooms: DOA error by RT60 and SNR, VAD, CPU, latency.
    Audio {
        /// Talker placements per condition.
        #[arg(long, default_value_t = 24)]
        placements: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Only one part, printed (--markdown writes the whole audio section): the hearing
        /// corpus (non-speech played four ways, real voices), or two people talking at once.
        #[arg(long, value_enum)]
        only: Option<AudioPartArg>,
    },
    /// The base: turns of 5°, 45°, 90°, 180°, -135° over the simulated Kobuki, real time.
    Base,
    /// The whole pipeline in a simulated meeting, real time: CPU per actor and in total,
    /// handler latency, drops, speech onset to turn command.
    Pipeline {
        #[arg(long, default_value = "pipelines/meeting.toml")]
        pipeline: PathBuf,
        #[arg(long, default_value = "fixtures/scenarios/demo.toml")]
        scenario: PathBuf,
    },
    /// The remote station's video: H.264 encoding time per 640x480 frame, its share of a
    /// core, the bitrate reached.
    Remote,
    /// The robot's own loudspeaker in simulated meetings: the remote attendee talking alone and
    /// over a local talker, through the meeting pipeline; echo cancellation's CPU.
    Loudspeaker,
    /// Vision: detection time per frame (YuNet, Haar), detection on the fixture photos, and
    /// speaking-face identification per 1-s window in simulated meetings and composites.
    Vision,
    /// The closed loop at scale: generated meetings (held-out seed 2, development seed 1)
    /// through our pipeline and the paper's, every metric side by side, and the time taken.
    Eval {
        /// Held-out meetings through our pipeline.
        #[arg(long, default_value_t = 200)]
        count: usize,
        /// How many of them also go through the paper's pipeline (default: all).
        #[arg(long)]
        paper_count: Option<usize>,
        /// Development meetings through our pipeline.
        #[arg(long, default_value_t = 20)]
        development: usize,
        /// Runs at once (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ModelArg {
    /// YuNet (2023mar) through OpenCV DNN, with our decoder.
    Yunet,
    /// The paper's Haar cascade (frontal face, default).
    Haar,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    /// SRP-PHAT over all mic pairs, sub-sample, azimuth × elevation search (ours).
    Srp,
    /// The paper's integer-lag GCC-PHAT on the two diagonals (baseline).
    Gcc2pair,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum AudioPartArg {
    /// The hearing corpus.
    Corpus,
    /// Two people talking at once.
    TwoTalkers,
    /// CPU of the audio chain and the latency of its first DOA.
    Cpu,
}

#[derive(Subcommand)]
enum BaseAction {
    /// Print battery, bumpers, wheel drops, cliffs and the gyro heading.
    Status,
    /// Rotate by DEG degrees from the heading at start (positive = counter-clockwise), then stop.
    Turn {
        #[arg(allow_hyphen_values = true)]
        degrees: f64,
    },
    /// Spin at DEG_PER_S degrees per second for --for seconds, then stop.
    Spin {
        #[arg(allow_hyphen_values = true)]
        deg_per_s: f64,
        #[arg(long = "for")]
        seconds: f64,
    },
    /// Send a stop and confirm the base is still.
    Stop,
}

/// A failure to report as one line with exit code 2.
struct Failure(String);

/// glibc's malloc, which OpenCV allocates through, told to keep its freed memory: by default it
/// maps big buffers (a frame, the network's input) afresh and gives a heap's top back past
/// 128 KiB, so every frame's buffers faulted in new zeroed pages. A simulated meeting run alone
/// took 7000 page faults per simulated second that way, about half of its time in the kernel
/// (docs/benchmarks.md). Both are settings, not a change to what is computed.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets two of malloc's parameters; it is called before any other
    // thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 4 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 64 << 20);
    }
}

fn main() -> ExitCode {
    keep_freed_memory();
    let cli = Cli::parse();
    init_logging(default_log_filter(&cli.command));
    let result = match cli.command {
        Command::Run {
            file,
            duration,
            events,
            stats,
            faults,
            no_reload,
            scenario,
            speed,
        } => run(
            &file,
            duration,
            events.as_deref(),
            stats,
            faults,
            !no_reload,
            scenario.as_deref(),
            speed,
        ),
        Command::Check { file } => check(&file),
        Command::Base { port, action } => base(&port, action),
        Command::Bench { markdown, what } => bench(what, markdown.as_deref()),
        Command::Scenarios {
            what: ScenariosWhat::Generate { count, seed, out },
        } => generate(count, seed, &out),
        Command::Faces {
            path,
            model,
            hfov,
            json,
            input_scale,
            annotate,
        } => faces(&path, model, hfov, json, input_scale, annotate),
        Command::Demo {
            scenario,
            pipeline,
            speed,
            report,
        } => demo(&scenario, &pipeline, speed, &report),
        Command::Eval {
            scenarios,
            pipelines,
            jobs,
            report,
            speed,
            json,
            faults,
        } => eval(
            &scenarios,
            EvalOptions {
                pipelines,
                jobs,
                report,
                speed,
                json,
                faults,
            },
        ),
        Command::Doa {
            file,
            array,
            mics,
            window_ms,
            method,
            json,
        } => doa(&file, &array, mics.as_deref(), window_ms, method, json),
    };
    result.unwrap_or_else(|Failure(message)| {
        eprintln!("avatar: {message}");
        ExitCode::from(2)
    })
}

/// Eval and the benches run hundreds of meetings: each run's lines (its driver's "base stopped")
/// would bury the progress bar and the report, so they log warnings and errors unless
/// `RUST_LOG` asks for more.
fn default_log_filter(command: &Command) -> &'static str {
    match command {
        Command::Eval { .. } | Command::Bench { .. } => "avatar=warn",
        _ => "avatar=info",
    }
}

fn init_logging(default_filter: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| default_filter.into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    // A panic inside an actor is a crash the supervisor handles; log it as one line.
    std::panic::set_hook(Box::new(|info| {
        let thread = std::thread::current().name().unwrap_or("?").to_string();
        tracing::error!("panic in thread {thread}: {info}");
    }));
}

/// The meeting a pipeline with simulated devices runs in when no --scenario names one.
const DEMO_SCENARIO: &str = "fixtures/scenarios/demo.toml";

fn load(file: &Path) -> Result<pipeline::PipelineSpec, Failure> {
    REGISTRY
        .load(file)
        .map_err(|errors| Failure(errors.to_string().replace('\n', "\navatar: ")))
}

fn check(file: &Path) -> Result<ExitCode, Failure> {
    let spec = load(file)?;
    println!(
        "{}: ok ({} actors, {} edges, {} groups, {} faults)",
        file.display(),
        spec.actors.len(),
        spec.edges.len(),
        spec.groups.len(),
        spec.faults.len()
    );
    Ok(ExitCode::SUCCESS)
}

#[allow(clippy::too_many_arguments)]
fn run(
    file: &Path,
    duration: Option<f64>,
    events: Option<&Path>,
    show_stats: bool,
    faults: Vec<FaultSpec>,
    watch: bool,
    scenario: Option<&Path>,
    speed: Pace,
) -> Result<ExitCode, Failure> {
    let spec = load(file)?;
    for f in &faults {
        if spec.actor(&f.actor).is_none() {
            return Err(Failure(format!(
                "--fault {f}: the pipeline has no actor \"{}\"",
                f.actor
            )));
        }
    }
    use avatar::pipeline::spec::SimulatedDevice;
    let simulated = spec.simulated();
    let scenario = match (scenario, simulated) {
        (Some(path), Some(_)) => Some(path.to_path_buf()),
        (Some(path), None) => {
            tracing::warn!(
                "{} uses no simulated device: --scenario {} is ignored",
                file.display(),
                path.display()
            );
            None
        }
        (None, Some(SimulatedDevice::Capture)) => {
            tracing::info!(
                "{} captures a simulated meeting: running in the demo meeting {DEMO_SCENARIO} (--scenario names another)",
                file.display()
            );
            Some(PathBuf::from(DEMO_SCENARIO))
        }
        (None, _) => None,
    };
    let world = scenario.map(|path| build_world(&path, speed)).transpose()?;
    // A simulated base alone needs no meeting: it runs on its own, in real time.
    let env = match (&world, simulated) {
        (Some(w), _) => w.env(),
        (None, Some(SimulatedDevice::Base)) => {
            avatar::sim::kobuki::standalone().map_err(Failure)?.0
        }
        (None, _) => Arc::new(Env::new()),
    };
    if let Some(path) = events {
        env.events.write_to(path).map_err(|e| {
            Failure(format!(
                "cannot write the event log {}: {e}",
                path.display()
            ))
        })?;
    }
    let (interrupt_tx, interrupt) = crossbeam_channel::bounded(1);
    ctrlc::set_handler(move || {
        let _ = interrupt_tx.try_send(());
    })
    .map_err(|e| Failure(format!("cannot handle Ctrl-C: {e}")))?;
    let mut runtime =
        Runtime::start(REGISTRY, spec, env.clone(), faults).map_err(|e| Failure(e.to_string()))?;
    let outcome = runtime.run(&RunLimits {
        duration_s: duration,
        interrupt: Some(interrupt),
        watch: watch.then(|| file.to_path_buf()),
    });
    let report = runtime.report();
    runtime.shutdown();
    if show_stats {
        print!("{}", stats::format_table(&report, env.events.wall()));
    }
    match outcome {
        Outcome::Escalated(message) => {
            eprintln!("avatar: the run escalated and stopped (base stopped first): {message}");
            Ok(ExitCode::from(3))
        }
        Outcome::SourceFinished => {
            tracing::info!("the source ended; pipeline drained and stopped");
            Ok(ExitCode::SUCCESS)
        }
        Outcome::DurationElapsed | Outcome::Interrupted => Ok(ExitCode::SUCCESS),
    }
}

fn base(port: &str, action: BaseAction) -> Result<ExitCode, Failure> {
    use avatar::base::manual::{self, BaseCommand};
    let command = match action {
        BaseAction::Status => BaseCommand::Status,
        BaseAction::Turn { degrees } => BaseCommand::Turn { degrees },
        BaseAction::Spin { deg_per_s, seconds } => BaseCommand::Spin {
            dps: deg_per_s,
            seconds,
        },
        BaseAction::Stop => BaseCommand::Stop,
    };
    let (interrupt_tx, interrupt) = crossbeam_channel::bounded(1);
    ctrlc::set_handler(move || {
        let _ = interrupt_tx.try_send(());
    })
    .map_err(|e| Failure(format!("cannot handle Ctrl-C: {e}")))?;
    // The environment of a simulated base keeps it running.
    let env = if port == "sim" {
        avatar::sim::kobuki::standalone().map_err(Failure)?.0
    } else {
        Arc::new(Env::new())
    };
    let report = manual::run(env, port, command, Default::default(), interrupt).map_err(Failure)?;
    println!("{report}");
    Ok(ExitCode::SUCCESS)
}

fn doa(
    file: &Path,
    array: &str,
    mics: Option<&str>,
    window_ms: u32,
    method: MethodArg,
    json: bool,
) -> Result<ExitCode, Failure> {
    use avatar::audio::{doa::DoaMethod, geometry::ArrayGeometry, offline::OfflineDoa, vad, wav};
    let geometry = match mics {
        Some(m) => ArrayGeometry::parse_mics(m).map_err(|e| Failure(format!("--mics: {e}")))?,
        None => ArrayGeometry::preset(array).ok_or_else(|| {
            Failure(format!(
                "--array: unknown array \"{array}\" (known: {})",
                ArrayGeometry::PRESETS.join(", ")
            ))
        })?,
    };
    if window_ms < 32 {
        return Err(Failure(format!(
            "--window-ms {window_ms}: a window must hold at least one 32 ms frame"
        )));
    }
    let wav::Recording {
        channels,
        sample_rate: rate,
        truncated,
    } = wav::read_planar(file).map_err(|e| Failure(e.to_string()))?;
    if let Some(cut) = truncated {
        eprintln!("avatar: warning: {}: {cut}", file.display());
    }
    if channels.len() != geometry.mics.len() {
        return Err(Failure(format!(
            "{}: {} channels, but the array has {} mics (channel k must be mic k)",
            file.display(),
            channels.len(),
            geometry.mics.len()
        )));
    }
    if rate != 16_000 {
        return Err(Failure(format!(
            "{}: {rate} Hz; the VAD and DOA expect 16000 Hz audio",
            file.display()
        )));
    }
    let method = match method {
        MethodArg::Srp => DoaMethod::Srp,
        MethodArg::Gcc2pair => DoaMethod::Gcc2pair,
    };
    let mut offline =
        OfflineDoa::new(&geometry, method, rate, vad::VadConfig::meeting()).map_err(Failure)?;
    let windows = offline
        .analyse(&channels, window_ms as f64 / 1000.0)
        .map_err(Failure)?;
    if json {
        for w in &windows {
            println!(
                "{}",
                serde_json::to_string(w).expect("plain numbers serialise")
            );
        }
    } else {
        println!(
            "{:>8} {:>8} {:>6} {:>9} {:>6} {:>7}",
            "t0_s", "t1_s", "voice", "azimuth", "conf", "dBFS"
        );
        for w in &windows {
            let az = w.azimuth_deg.map_or("-".to_string(), |a| format!("{a:.1}"));
            let second = w.sources.get(1).map_or(String::new(), |s| {
                format!("  also {:.1} ({:.2})", s.azimuth_deg, s.confidence)
            });
            println!(
                "{:>8.3} {:>8.3} {:>6} {:>9} {:>6.2} {:>7.1}{second}",
                w.t0,
                w.t1,
                if w.voice { "yes" } else { "no" },
                az,
                w.confidence,
                w.level_dbfs
            );
        }
        println!("\n{}", voice_level_note(&windows));
    }
    Ok(ExitCode::SUCCESS)
}

/// What the recording's voice level says about the VAD's `input_gain_db`: earshot's and
/// Silero's scores depend on the level, and a real array's depends on its preamplifier.
fn voice_level_note(windows: &[avatar::audio::offline::WindowDoa]) -> String {
    use avatar::audio::vad::{SIMULATED_TALKER_DBFS, VadConfig};
    let mut levels: Vec<f64> = windows
        .iter()
        .filter(|w| w.voice)
        .map(|w| w.level_dbfs)
        .collect();
    if levels.is_empty() {
        let Some(loudest) = windows.iter().map(|w| w.level_dbfs).reduce(f64::max) else {
            return "no voice heard: the recording is shorter than one window".into();
        };
        return format!(
            "no voice heard; the loudest window is at {loudest:.1} dBFS (a voice far quieter than {SIMULATED_TALKER_DBFS} dBFS may need a larger input_gain_db)"
        );
    }
    levels.sort_by(f64::total_cmp);
    let median = levels[levels.len() / 2];
    format!(
        "voice windows: {}, median level {median:.1} dBFS; for talkers at this level set the VAD's input_gain_db to about {:.0} dB (pipelines/meeting.toml's {:.0} dB is for {SIMULATED_TALKER_DBFS} dBFS)",
        levels.len(),
        VadConfig::input_gain_for(median),
        VadConfig::meeting().input_gain_db
    )
}

fn generate(count: usize, seed: u64, out: &Path) -> Result<ExitCode, Failure> {
    use avatar::pipeline::diag::SourceText;
    std::fs::create_dir_all(out).map_err(|e| Failure(format!("{}: {e}", out.display())))?;
    for (name, text) in avatar::sim::generate::meetings(count, seed) {
        let path = out.join(&name);
        // Every file must be valid input to `avatar eval`: checked before it is written.
        avatar::sim::scenario::Scenario::parse(&SourceText::new(path.display().to_string(), &text))
            .map_err(|e| Failure(format!("generated an invalid scenario: {e}")))?;
        std::fs::write(&path, text).map_err(|e| Failure(format!("{}: {e}", path.display())))?;
    }
    println!("{count} meetings (seed {seed}) in {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn bench(what: BenchWhat, markdown: Option<&Path>) -> Result<ExitCode, Failure> {
    let (name, report) = match what {
        BenchWhat::Audio { only: Some(_), .. } if markdown.is_some() => {
            return Err(Failure(
                "bench audio --only prints its part; --markdown writes the whole audio section, run it without --only".into(),
            ));
        }
        BenchWhat::Audio {
            placements,
            seed,
            only,
        } => (
            "audio",
            avatar::bench::audio::run(&avatar::bench::audio::Options {
                placements,
                seed,
                only: only.map(|o| match o {
                    AudioPartArg::Corpus => avatar::bench::audio::AudioPart::Corpus,
                    AudioPartArg::TwoTalkers => avatar::bench::audio::AudioPart::TwoTalkers,
                    AudioPartArg::Cpu => avatar::bench::audio::AudioPart::Cpu,
                }),
            }),
        ),
        BenchWhat::Base => ("base", avatar::bench::base::run()),
        BenchWhat::Vision => ("vision", avatar::bench::vision::run()),
        BenchWhat::Remote => ("remote", avatar::bench::remote::run()),
        BenchWhat::Loudspeaker => ("loudspeaker", avatar::bench::loudspeaker::run()),
        BenchWhat::Eval {
            count,
            paper_count,
            development,
            jobs,
        } => (
            "eval",
            avatar::bench::eval::run(&avatar::bench::eval::Options {
                count,
                paper_count: paper_count.unwrap_or(count),
                development,
                jobs: jobs
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get())),
            }),
        ),
        BenchWhat::Pipeline { pipeline, scenario } => (
            "pipeline",
            avatar::bench::pipeline::run(&pipeline, &scenario),
        ),
    };
    let report = report.map_err(Failure)?;
    print!("{report}");
    if let Some(path) = markdown {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(Failure(format!("{}: {e}", path.display()))),
        };
        let measured = format!(
            "measured on this machine ({} cores), release build, one run (the git log dates it)",
            std::thread::available_parallelism().map_or(0, |n| n.get())
        );
        let text = avatar::bench::replace_section(&text, name, &measured, &report);
        std::fs::write(path, text).map_err(|e| Failure(format!("{}: {e}", path.display())))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn build_world(path: &Path, speed: Pace) -> Result<Arc<avatar::sim::world::World>, Failure> {
    use avatar::sim::{scenario::Scenario, world::World};
    let scenario =
        Scenario::load(path).map_err(|e| Failure(e.to_string().replace('\n', "\navatar: ")))?;
    let geometry =
        avatar::audio::geometry::ArrayGeometry::preset("respeaker4").expect("preset exists");
    let world = World::build(scenario, &geometry, speed).map_err(Failure)?;
    Ok(Arc::new(world))
}

fn load_scenario(path: &Path) -> Result<avatar::sim::scenario::Scenario, Failure> {
    avatar::sim::scenario::Scenario::load(path)
        .map_err(|e| Failure(e.to_string().replace('\n', "\navatar: ")))
}

/// `--speed`: a positive number of simulated seconds per wall second, or "max".
fn parse_pace(s: &str) -> Result<Pace, String> {
    if s == "max" {
        return Ok(Pace::Max);
    }
    match s.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(Pace::Speed(x)),
        _ => Err(format!(
            "expected a positive number of simulated seconds per wall second, or \"max\"; got {s:?}"
        )),
    }
}

fn pace_label(pace: Pace) -> String {
    match pace {
        Pace::Max => "as fast as the CPU allows".into(),
        Pace::Speed(x) => format!("at {x}x"),
    }
}

fn demo(
    scenario_path: &Path,
    pipeline: &Path,
    speed: Pace,
    report: &Path,
) -> Result<ExitCode, Failure> {
    use avatar::eval::{metrics, plot, run, timeline::Timeline};
    let scenario = load_scenario(scenario_path)?;
    println!(
        "avatar demo: {} ({:.0} s, {} people) with {}, {}; building the room...",
        scenario.name,
        scenario.duration_s,
        scenario.people.len(),
        pipeline.display(),
        pace_label(speed)
    );
    let mut timeline = Timeline::new(&scenario);
    let cfg = run::RunConfig {
        pipeline: pipeline.to_path_buf(),
        pace: speed,
        faults: Vec::new(),
    };
    let result = run::run_scenario(scenario.clone(), &cfg, &mut |e| {
        for line in timeline.lines(e) {
            println!("{line}");
        }
    })
    .map_err(Failure)?;
    std::fs::create_dir_all(report).map_err(|e| Failure(format!("{}: {e}", report.display())))?;
    let events_path = report.join("events.jsonl");
    let mut log = String::new();
    for e in &result.events {
        log.push_str(&serde_json::to_string(e).expect("events are plain data"));
        log.push('\n');
    }
    std::fs::write(&events_path, log)
        .map_err(|e| Failure(format!("{}: {e}", events_path.display())))?;
    let metrics_json =
        serde_json::to_string_pretty(&result.metrics).expect("plain numbers serialise");
    std::fs::write(report.join("metrics.json"), metrics_json)
        .map_err(|e| Failure(format!("{}: {e}", report.display())))?;
    plot::timeline_svg(&report.join("timeline.svg"), &scenario, &result.events).map_err(Failure)?;
    println!(
        "\n{}",
        metrics::table(std::slice::from_ref(&result.metrics))
    );
    print!("{}", stats::format_table(&result.report, result.sim_s));
    println!(
        "report: {} (events.jsonl, metrics.json, timeline.svg)",
        report.display()
    );
    Ok(ExitCode::SUCCESS)
}

struct EvalOptions {
    pipelines: Vec<PathBuf>,
    jobs: Option<usize>,
    report: Option<PathBuf>,
    speed: Pace,
    json: bool,
    faults: Vec<FaultSpec>,
}

fn eval(paths: &[PathBuf], o: EvalOptions) -> Result<ExitCode, Failure> {
    use avatar::eval::{batch, metrics, report};
    let scenarios = paths
        .iter()
        .map(|p| load_scenario(p))
        .collect::<Result<Vec<_>, _>>()?;
    for p in &o.pipelines {
        load(p)?;
    }
    let jobs = o
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let total_s: f64 =
        scenarios.iter().map(|s| s.duration_s).sum::<f64>() * o.pipelines.len() as f64;
    let bar = indicatif::ProgressBar::new(total_s.ceil() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:<28} [{bar:40}] {pos}/{len} simulated s, {elapsed} ({eta} left)",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    let runs = o.pipelines.len() * scenarios.len();
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let cfg = batch::BatchConfig {
        pipelines: o.pipelines.clone(),
        pace: o.speed,
        faults: o.faults,
        jobs,
        keep_events: o.report.is_some(),
    };
    // Simulated milliseconds done, over all runs: runs advance by fractions of a second.
    let done_ms = std::sync::atomic::AtomicU64::new(0);
    let results = batch::run_all(&scenarios, &cfg, &|p| match p {
        batch::Progress::Advanced(s) => {
            let ms = done_ms.fetch_add((s * 1e3) as u64, std::sync::atomic::Ordering::Relaxed);
            bar.set_position((ms + (s * 1e3) as u64) / 1000);
        }
        batch::Progress::Finished { scenario, .. } => {
            let n = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            bar.set_message(format!("{n}/{runs} runs, last {scenario}"));
        }
    });
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let mut failed = 0;
    for r in &results {
        match &r.result {
            Ok(run) if o.json => println!(
                "{}",
                serde_json::json!({
                    "pipeline": report::pipeline_name(&o.pipelines[r.pipeline]),
                    "metrics": run.metrics,
                })
            ),
            Ok(_) => {}
            Err(e) => {
                failed += 1;
                eprintln!(
                    "avatar: {} through {}: {e}",
                    scenarios[r.scenario].name,
                    o.pipelines[r.pipeline].display()
                );
            }
        }
    }
    let overall = report::overall_by_pipeline(o.pipelines.len(), &results);
    let header = format!(
        "{} scenarios through {} pipeline(s): {:.0} simulated s in {:.0} s on {jobs} job(s) ({:.1}x real time)",
        scenarios.len(),
        o.pipelines.len(),
        total_s,
        wall_s,
        total_s / wall_s.max(1e-9)
    );
    if o.json {
        for (p, m) in o.pipelines.iter().zip(&overall) {
            println!(
                "{}",
                serde_json::json!({"pipeline": report::pipeline_name(p), "overall": m})
            );
        }
    } else {
        for (p, path) in o.pipelines.iter().enumerate() {
            if o.pipelines.len() > 1 {
                println!("{}:", path.display());
            }
            let mut rows = batch::metrics_of(&results, p);
            rows.push(overall[p].clone());
            print!("{}", metrics::table(&rows));
        }
        if o.pipelines.len() > 1 {
            print!("\n{}", report::comparison(&o.pipelines, &overall));
        }
        println!("{header}");
    }
    if let Some(dir) = &o.report {
        report::write(dir, &o.pipelines, &scenarios, &results, &header).map_err(Failure)?;
        eprintln!("report: {}", dir.join("summary.md").display());
    }
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn faces(
    path: &Path,
    model: ModelArg,
    hfov: f64,
    json: bool,
    input_scale: f32,
    annotate: Option<PathBuf>,
) -> Result<ExitCode, Failure> {
    use avatar::vision::{detect::FaceModel, offline};
    if !(hfov > 1.0 && hfov < 179.0) {
        return Err(Failure(format!(
            "--hfov {hfov}: expected a field of view between 1 and 179 degrees"
        )));
    }
    if !(input_scale > 0.05 && input_scale <= 1.0) {
        return Err(Failure(format!(
            "--input-scale {input_scale}: expected more than 0.05 and at most 1"
        )));
    }
    let (model, file) = match model {
        ModelArg::Yunet => (FaceModel::Yunet, "models/face_detection_yunet_2023mar.onnx"),
        ModelArg::Haar => (
            FaceModel::Haar,
            "models/haarcascade_frontalface_default.xml",
        ),
    };
    let opts = offline::Options {
        model,
        model_path: avatar::fixtures::path(file).map_err(Failure)?,
        hfov_deg: hfov,
        score_threshold: avatar::actors::face_detector::DEFAULT_SCORE_THRESHOLD,
        input_scale,
        annotate,
    };
    let mut total = 0usize;
    let frames = offline::analyse(path, &opts, |r| {
        total += r.faces.len();
        if json {
            println!(
                "{}",
                serde_json::to_string(r).expect("plain numbers serialise")
            );
        } else if r.faces.is_empty() {
            println!("frame {:>4} t={:>7.3}s: no face", r.frame, r.t);
        } else {
            let list: Vec<String> = r
                .faces
                .iter()
                .map(|f| {
                    let speaking = match f.speaking {
                        Some(true) => " speaking",
                        Some(false) => "",
                        None => " (cannot tell if speaking)",
                    };
                    format!(
                        "#{} at {:.1}° ({:.0}x{:.0} px, score {:.2}){speaking}",
                        f.id, f.bearing_deg, f.w, f.h, f.score
                    )
                })
                .collect();
            println!("frame {:>4} t={:>7.3}s: {}", r.frame, r.t, list.join("; "));
        }
    })
    .map_err(Failure)?;
    if !json {
        println!("{frames} frames, {total} faces");
    }
    Ok(ExitCode::SUCCESS)
}
