//! Helpers of the `rths` command's tests: run it, a fresh folder, headless
//! Chromium. Each test file uses what it needs.
#![allow(dead_code)]

use std::{
    path::{Path, PathBuf},
    process::{Command, Output},
};

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `rths args…` from the workspace root.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run rths")
}

/// `rths args…`, which must succeed; its standard output.
pub fn rths(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "rths {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A fresh temporary folder `rths-<file>-<pid>-<name>`.
pub fn dir(file: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rths-{file}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Headless Chromium on `page` with `args` (after its scripts ran).
pub fn chromium(args: &[&str], page: &Path) -> Output {
    Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--virtual-time-budget=20000",
        ])
        .args(args)
        .arg(format!("file://{}", page.canonicalize().unwrap().display()))
        .output()
        .expect("chromium (Debian's package; .ci/run installs it)")
}
