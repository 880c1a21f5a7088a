//! The `accuracy` example as a user runs it: options it cannot compare refused by name.

mod common;

use common::cli::{accuracy_binary, temp_dir};
use std::process::Command;

#[test]
fn a_normalisation_that_changes_the_brdf_is_refused() {
    // Conserving scales the lobe to send Ks at every angle: the reference renders the exact
    // BRDF, so comparing the two would report the model's difference as FIAT's error.
    let dir = temp_dir("accuracy-cli");
    let out = Command::new(accuracy_binary())
        .args(["--scenes", "scene2a", "--size", "8", "--spp", "4"])
        .args(["--normalisation", "conserving", "--out"])
        .arg(&dir)
        .output()
        .expect("run accuracy");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("--normalisation conserving"), "{err}");
    assert!(
        std::fs::read_dir(&dir).map_or(true, |mut d| d.next().is_none()),
        "nothing rendered"
    );
}
