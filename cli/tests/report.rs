//! The report of a 30 s run (issue 34), rendered in headless Chromium: a
//! screenshot at 1400 px wide, and DOM checks that the summary card (its
//! criteria marked pass or fail against Table 6.1's bounds), every plot
//! (drawn) and every unit label are there; the page fetches nothing, is
//! ≤ 5 MB, and its PSDs resolve 0.1 Hz.

mod common;

use std::path::PathBuf;

use common::{chromium, rths, s};

fn dir(name: &str) -> PathBuf {
    common::dir("report", name)
}

#[test]
fn a_30_s_report_reads_at_a_glance_in_chromium() {
    let d = dir("thirty");
    let (a, b) = (d.join("passive-off.csv"), d.join("semi-active.csv"));
    let dur = ["--duration", "30"];
    rths(
        &[
            &[
                "simulate",
                "--model",
                "configs/models/shake-table-poff.toml",
                "--out",
                s(&a),
            ][..],
            &dur,
        ]
        .concat(),
    );
    rths(
        &[
            &[
                "simulate",
                "--model",
                "configs/models/shake-table-sa.toml",
                "--out",
                s(&b),
            ][..],
            &dur,
        ]
        .concat(),
    );
    let rep = d.join("report");
    rths(&["compare", s(&a), s(&b), "--report", s(&rep)]);
    let page = rep.join("index.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.len() <= 5 << 20, "{} bytes", html.len());
    // Offline: no address outside the page, no request made by a script.
    for remote in [
        "src=\"http",
        "href=\"http",
        "fetch(",
        "XMLHttpRequest",
        "@import",
    ] {
        assert!(!html.contains(remote), "the page refers to {remote}");
    }
    let figures = html.matches("<figure class=\"fig\"").count();
    // Six floor channels × 6 plots, the two damper loops, the tracking and
    // the synchronization subspace plot.
    assert!(figures >= 6 * 6 + 4, "{figures} plots");
    for id in [
        "damper-force-displacement",
        "damper-force-velocity",
        "tracking",
        "synchronization",
    ] {
        assert!(html.contains(&format!("id=\"{id}\"")), "no {id} plot");
    }
    // The PSDs of 30 s at 5 kHz resolve 0.1 Hz (65536-sample segments).
    assert!(html.contains("Δf = 0.076 Hz"), "PSD resolution");

    let dom = String::from_utf8_lossy(&chromium(&["--dump-dom"], &page).stdout).into_owned();
    let status = format!("plots drawn: {figures} of {figures} in ");
    assert!(
        dom.contains(&status),
        "expected '{status}' in the rendered page"
    );
    let ms = dom
        .split(&status)
        .nth(1)
        .and_then(|t| t.split(" ms").next())
        .unwrap_or("?");
    println!(
        "{figures} plots drawn in {ms} ms; HTML {} bytes",
        html.len()
    );
    assert_eq!(dom.matches("data-drawn=\"1\"").count(), figures);
    // The card: first in the body, both files, every criterion with its
    // bound and a result.
    let card = dom
        .split("<section id=\"card\"")
        .nth(1)
        .expect("a summary card");
    let card = card.split("</section>").next().unwrap();
    assert!(dom.find("id=\"card\"") < dom.find("class=\"grid\""));
    assert!(card.contains(s(&a)) && card.contains(s(&b)));
    for j in [
        "J1 RMS displacement",
        "J4 peak acceleration",
        "J6 acceleration / range",
        "average J1–J6",
    ] {
        assert!(card.contains(j), "{j} not on the card");
    }
    let results = card.matches("<td class=\"pass\">pass</td>").count()
        + card.matches("<td class=\"fail\">fail</td>").count();
    assert_eq!(results, 7, "a result per bounded criterion");
    // Each bounded cell (7 criteria × 3 floors) is marked pass or fail.
    assert!(
        card.matches("class=\"pass\"").count() + card.matches("class=\"fail\"").count() >= 7 * 3
    );
    // Units that fit: drift in mm, acceleration in m/s², damper force in
    // kN or N, frequency in Hz, PSDs in their squared units.
    let units: Vec<&str> = dom
        .split("<span class=\"unit\">")
        .skip(1)
        .filter_map(|t| t.split("</span>").next())
        .collect();
    assert_eq!(units.len(), 2 * figures, "an x and a y label per plot");
    for u in [
        "x1 [mm]",
        "a1 [m/s²]",
        "f [Hz]",
        "PSD [mm²/Hz]",
        "t [s]",
        "error [%]",
    ] {
        assert!(units.contains(&u), "no {u:?} label: {units:?}");
    }
    assert!(units.iter().any(|u| u.starts_with("fd [")), "{units:?}");
    assert!(!units.iter().any(|u| u.contains("e-")), "{units:?}");

    // The screenshot at 1400 px wide: the card and the first rows of plots.
    let shot = d.join("report.png");
    let o = chromium(
        &[
            "--window-size=1400,1800",
            &format!("--screenshot={}", s(&shot)),
        ],
        &page,
    );
    assert!(
        shot.exists(),
        "no screenshot: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let png = std::fs::read(&shot).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    assert_eq!(width, 1400);
    // A page of drawn plots, not a blank one.
    assert!(png.len() > 100_000, "{} bytes", png.len());
}
