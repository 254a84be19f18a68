//! `rths launch` and `rths log` reject bad input with exit 2 naming the file
//! and field, before any node starts.

use std::{
    path::{Path, PathBuf},
    process::Command,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rths-launch-input-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn fails(args: &[&str], needles: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_rths"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: {err:?} lacks {n:?}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

fn variant(name: &str, edit: impl Fn(String) -> String) -> String {
    let text = std::fs::read_to_string(root().join("launch/all-simulated.toml")).unwrap();
    let text = text.replace(
        "\"../configs",
        &format!("\"{}/configs", root().canonicalize().unwrap().display()),
    );
    let p = tmp(name).join(format!("{name}.toml"));
    std::fs::write(&p, edit(text)).unwrap();
    p.display().to_string()
}

#[test]
fn bad_launch_files_exit_2() {
    let l = variant("malformed", |t| t.replace("[sites.local]", "[sites.local"));
    fails(&["launch", &l], &["malformed.toml"]);
    let l = variant("nomode", |t| {
        t.replace("mode = \"lockstep\"", "mode = \"fast\"")
    });
    fails(&["launch", &l], &["nomode.toml", "mode"]);
    let l = variant("nonode", |t| {
        t.replace("name = \"plant\"", "name = \"plantx\"")
    });
    fails(&["launch", &l], &["nonode.toml", "plant"]);
    let l = variant("badsite", |t| {
        t.replacen("site = \"local\"", "site = \"mars\"", 1)
    });
    fails(&["launch", &l], &["badsite.toml", "site", "mars"]);
    let l = variant("endpoint", |t| {
        t.replacen("listen = \"tcp/127.0.0.1:47401\"", "listen = \"47401\"", 1)
    });
    fails(&["launch", &l], &["endpoint.toml", "listen"]);
    let l = variant("badmodel", |t| t.replace("rths-sa.toml", "nope.toml"));
    fails(&["launch", &l], &["nope.toml", "cannot read"]);
    fails(&["launch", "launch/two-site.toml"], &["--site"]);
    fails(
        &["launch", "launch/two-site.toml", "--site", "numerical"],
        &["--run"],
    );
    fails(
        &[
            "launch",
            "launch/two-site.toml",
            "--site",
            "moon",
            "--run",
            "r",
        ],
        &["--site", "moon"],
    );
    fails(
        &["launch", "launch/all-simulated.toml", "--run", "a/b"],
        &["--run"],
    );
}

#[test]
fn bad_logs_exit_2() {
    let d = tmp("logs");
    let foreign = d.join("foreign.mcap");
    std::fs::write(&foreign, b"this is not an MCAP file").unwrap();
    fails(
        &["log", "info", foreign.to_str().unwrap()],
        &["foreign.mcap", "MCAP"],
    );
    fails(
        &["log", "export", foreign.to_str().unwrap(), "--csv"],
        &["foreign.mcap"],
    );
    fails(
        &["log", "info", d.join("missing.mcap").to_str().unwrap()],
        &["missing.mcap", "cannot read"],
    );
}
