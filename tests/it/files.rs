//! Pipeline files: every valid one checks, every invalid one gives exactly the errors in its
//! `.err` file, each naming the file, line and column.

use std::path::{Path, PathBuf};

fn files(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    assert!(!v.is_empty(), "no pipeline files in {dir}");
    v
}

#[test]
fn valid_pipeline_files_check() {
    for dir in ["tests/pipelines/valid", "pipelines"] {
        for f in files(dir) {
            if let Err(e) = avatar::actors::REGISTRY.load(&f) {
                panic!("{}: {e}", f.display());
            }
        }
    }
}

#[test]
fn invalid_pipeline_files_give_exactly_their_errors() {
    for f in files("tests/pipelines/invalid") {
        let expected = std::fs::read_to_string(f.with_extension("err"))
            .unwrap_or_else(|_| panic!("{} has no .err file", f.display()));
        let got = match avatar::actors::REGISTRY.load(Path::new(&f)) {
            Ok(_) => panic!("{} was accepted", f.display()),
            Err(e) => e.to_string(),
        };
        assert_eq!(got.trim_end(), expected.trim_end(), "{}", f.display());
        for line in got.lines() {
            assert!(
                line.starts_with(&format!("{}:", f.display())),
                "{line}: must start with the file and position"
            );
        }
    }
}
