//! The layout shows the architecture: robot code never names the simulator, and the main
//! modules depend on each other one way only. Read from the source itself.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The source files of a top-level module: `src/<m>.rs` or everything under `src/<m>/`.
fn files_of(module: &str) -> Vec<std::path::PathBuf> {
    let single = Path::new("src").join(format!("{module}.rs"));
    if single.is_file() {
        return vec![single];
    }
    let mut out = Vec::new();
    let mut stack = vec![Path::new("src").join(module)];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    out
}

/// The code of a file without its comments' lines and its unit tests (a test may reach across).
fn code_of(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let before_tests = text.split("#[cfg(test)]").next().unwrap_or("");
    before_tests
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

const LAYERS: [&str; 5] = ["pipeline", "runtime", "actors", "base", "sim"];

fn dependencies() -> BTreeMap<&'static str, BTreeSet<&'static str>> {
    LAYERS
        .iter()
        .map(|&m| {
            let code: String = files_of(m).iter().map(|p| code_of(p)).collect();
            let uses = LAYERS
                .iter()
                .copied()
                .filter(|&other| other != m && code.contains(&format!("crate::{other}::")))
                .collect();
            (m, uses)
        })
        .collect()
}

#[test]
fn robot_code_never_names_the_simulator() {
    for m in ["base", "actors", "runtime"] {
        for f in files_of(m) {
            let code = code_of(&f);
            assert!(
                !code.contains("sim::"),
                "{} names the simulator",
                f.display()
            );
        }
    }
}

#[test]
fn pipeline_runtime_actors_base_and_sim_form_no_cycle() {
    let deps = dependencies();
    // Depth-first search for a path back to the start.
    fn reaches(
        deps: &BTreeMap<&'static str, BTreeSet<&'static str>>,
        from: &'static str,
        to: &str,
        seen: &mut BTreeSet<&'static str>,
    ) -> bool {
        deps[from]
            .iter()
            .any(|&next| next == to || (seen.insert(next) && reaches(deps, next, to, seen)))
    }
    for m in LAYERS {
        assert!(
            !reaches(&deps, m, m, &mut BTreeSet::new()),
            "{m} depends on itself through {deps:?}"
        );
    }
    // And the direction is the intended one.
    assert!(deps["runtime"].contains("pipeline"));
    assert!(deps["actors"].contains("runtime"));
    assert!(deps["sim"].contains("runtime"));
}

#[test]
fn the_code_cites_only_documents_of_this_repository() {
    for m in [
        "actors",
        "angles",
        "attention",
        "audio",
        "base",
        "bench",
        "eval",
        "fixtures",
        "messages",
        "pipeline",
        "runtime",
        "sim",
        "station",
        "vision",
    ] {
        for f in files_of(m) {
            let text = std::fs::read_to_string(&f).unwrap();
            assert!(
                !text.contains("DESIGN.md"),
                "{} cites DESIGN.md, which is not in this repository (cite docs/design.md)",
                f.display()
            );
        }
    }
    assert!(Path::new("docs/design.md").is_file());
}
