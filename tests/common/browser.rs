//! A real headless Chromium for the pages' tests.

use std::path::{Path, PathBuf};
use std::process::Command;

fn chromium() -> PathBuf {
    for candidate in ["/usr/bin/chromium", "/usr/bin/chromium-browser"] {
        if Path::new(candidate).is_file() {
            return candidate.into();
        }
    }
    panic!("Chromium is not installed (apt-get install chromium; .ci/run does it)");
}

/// Chromium without a sandbox, network extras or a GPU, with its own profile in `profile` and a
/// window of `size` (px); add `--dump-dom` or `--screenshot=FILE` and the URL.
pub fn headless(profile: &Path, size: (u32, u32)) -> Command {
    let mut cmd = Command::new(chromium());
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--virtual-time-budget=8000",
    ])
    .arg(format!("--window-size={},{}", size.0, size.1))
    .arg(format!("--user-data-dir={}", profile.display()));
    cmd
}

/// Runs Chromium to the end and insists that it succeeded.
fn succeed(mut cmd: Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The page's DOM after its scripts ran, and a screenshot of it (PNG bytes), from two runs.
pub fn dom_and_screenshot(dir: &Path, url: &str, size: (u32, u32)) -> (String, Vec<u8>) {
    let mut dom = headless(&dir.join("profile-dom"), size);
    dom.arg("--dump-dom").arg(url);
    let dom = succeed(dom);
    let shot = dir.join("screenshot.png");
    let mut screenshot = headless(&dir.join("profile-shot"), size);
    screenshot
        .arg(format!("--screenshot={}", shot.display()))
        .arg(url);
    succeed(screenshot);
    let png = std::fs::read(&shot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    (String::from_utf8_lossy(&dom.stdout).into_owned(), png)
}
