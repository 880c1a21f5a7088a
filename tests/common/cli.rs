//! Running the `render` example as a user does: built once per test binary with cargo into its
//! own target folder (`target/render-cli`, so it does not wait for the lock of the build
//! running the tests; `cargo test` builds examples as test harnesses, not as programs).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{mpsc, OnceLock};
use std::time::Duration;

/// The path of the built `render` program.
pub fn render_binary() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| example_binary("render")).clone()
}

/// The `walkthrough` example, built as [`render_binary`] builds `render`.
pub fn walkthrough_binary() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| example_binary("walkthrough")).clone()
}

/// The `accuracy` example, built as [`render_binary`] builds `render`.
pub fn accuracy_binary() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| example_binary("accuracy")).clone()
}

/// Builds example `name` from the current sources into a target folder of the tests' own.
fn example_binary(name: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let target = root.join("target").join("render-cli");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let status = Command::new(cargo)
        .args(["build", "--quiet", "--example", name])
        .env("CARGO_TARGET_DIR", &target)
        .current_dir(&root)
        .status()
        .expect("run cargo");
    assert!(status.success(), "building the {name} example failed");
    target
        .join("debug")
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX))
}

/// `render` with `args`, run to its end.
pub fn render(args: &[&str]) -> Output {
    Command::new(render_binary())
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("run render")
}

/// Asserts that `render args` exits 1 with an `error: ` message (no panic, no backtrace) that
/// contains every one of `words`; returns the message.
pub fn assert_fails_naming(args: &[&str], words: &[&str]) -> String {
    let out = render(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{args:?}: stderr {err}");
    assert!(err.starts_with("error: "), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(!err.contains("backtrace"), "{args:?}: {err}");
    for w in words {
        assert!(err.contains(w), "{args:?}: `{err}` should mention {w}");
    }
    err
}

/// A fresh folder of this test process under the temporary folder.
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiat-render-cli-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `render` with `args` started (with `TMPDIR` set to `tmp` if given), its stdout discarded,
/// its stderr read line by line on a thread and sent to the receiver.
pub fn spawn_render(args: &[&str], tmp: Option<&Path>) -> (Child, mpsc::Receiver<String>) {
    let mut command = Command::new(render_binary());
    command
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if let Some(tmp) = tmp {
        command.env("TMPDIR", tmp);
    }
    let mut child = command.spawn().expect("start render");
    let stderr = child.stderr.take().expect("stderr piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (child, rx)
}

/// Reads lines of `rx` into `seen` until `count` of them start with `prefix`; panics, naming
/// what it saw, when none comes for 300 s.
pub fn wait_for_lines(
    rx: &mpsc::Receiver<String>,
    seen: &mut Vec<String>,
    prefix: &str,
    count: usize,
) {
    while seen.iter().filter(|l| l.starts_with(prefix)).count() < count {
        match rx.recv_timeout(Duration::from_secs(300)) {
            Ok(line) => seen.push(line),
            Err(e) => panic!("render did not write `{prefix}` {count} times ({e}): {seen:?}"),
        }
    }
}
