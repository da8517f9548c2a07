//! `muv::plot`: every figure of a run directory is written as a real PNG and SVG, with and
//! without a comparison run, and a directory that is not a run is refused with its name.

use std::path::{Path, PathBuf};

use muv::control::ControllerKind;
use muv::plot::{PlotError, plot_run};
use muv::sim::{SimConfig, run};

/// A scratch directory removed when dropped (also when a test fails).
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("muv-plot-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch directory");
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn sim(dir: &Path, controller: ControllerKind) {
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml");
    run(&SimConfig {
        scenario,
        overrides: vec!["scenario.duration=20".parse().expect("override")],
        controller,
        out: Some(dir.to_path_buf()),
        quiet: true,
        force: false,
        faults: Default::default(),
    })
    .expect("simulation");
}

const SINGLE: [&str; 15] = [
    "trajectory-3d",
    "trajectory-xy",
    "trajectory-xz",
    "trajectory-yz",
    "position-attitude-errors",
    "velocity-errors",
    "disturbance-f1",
    "gamma-hat",
    "formation-error",
    "inter-event-intervals",
    "trigger-counts",
    "thrusters-f1",
    "thrusters-f2",
    "thrusters-f3",
    "thrusters-f4",
];
const COMPARE: [&str; 2] = ["compare-formation-error", "compare-formation-error-log"];

fn check_figures(dir: &Path, written: &[PathBuf], names: &[&str]) {
    let figures = dir.join("figures");
    let mut expected: Vec<PathBuf> =
        names.iter().flat_map(|n| [figures.join(format!("{n}.png")), figures.join(format!("{n}.svg"))]).collect();
    let mut got = written.to_vec();
    expected.sort();
    got.sort();
    assert_eq!(got, expected, "plot_run must return exactly the figures it wrote");
    for name in names {
        let png = figures.join(format!("{name}.png"));
        let bytes = std::fs::read(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}: not a PNG", png.display());
        assert!(bytes.len() > 10_000, "{}: only {} bytes", png.display(), bytes.len());
        // The IHDR chunk: width and height, big-endian, at bytes 16..24.
        let width = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
        assert!(width >= 1200, "{}: {width} px wide", png.display());
        let svg = figures.join(format!("{name}.svg"));
        let text = std::fs::read_to_string(&svg).unwrap_or_else(|e| panic!("{}: {e}", svg.display()));
        let head = text.trim_start();
        assert!(head.starts_with("<svg") || head.starts_with("<?xml"), "{}: not an SVG", svg.display());
        assert!(text.len() > 1_000 && text.contains("</svg>"), "{}: empty or truncated SVG", svg.display());
    }
}

#[test]
fn plots_every_figure_of_a_run_and_a_comparison() {
    let et = Scratch::new("afxdo-et");
    let ndo = Scratch::new("ndo-dsc");
    sim(&et.0, ControllerKind::AfxdoEt);
    sim(&ndo.0, ControllerKind::NdoDsc);

    let written = plot_run(&et.0, Some(&ndo.0)).expect("plot with comparison");
    let all: Vec<&str> = SINGLE.iter().chain(COMPARE.iter()).copied().collect();
    check_figures(&et.0, &written, &all);

    let written = plot_run(&ndo.0, None).expect("plot without comparison");
    check_figures(&ndo.0, &written, &SINGLE);
    assert!(!ndo.0.join("figures/compare-formation-error.png").exists());

    // A comparison that is not a run is refused by its name.
    let missing = et.0.join("no-such-run");
    let err = plot_run(&et.0, Some(&missing)).expect_err("the comparison is not a run");
    assert!(err.to_string().contains(&missing.display().to_string()), "{err}");
}

#[test]
fn a_directory_without_report_json_is_refused_by_name() {
    let empty = Scratch::new("not-a-run");
    let err = plot_run(&empty.0, None).expect_err("an empty directory is not a run");
    assert!(matches!(err, PlotError::NotARun { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains(&empty.0.display().to_string()), "{msg}");
    assert!(msg.contains("report.json"), "{msg}");
    assert!(!empty.0.join("figures").exists(), "nothing is written for a directory that is not a run");

    let missing = empty.0.join("no-such-run");
    let err = plot_run(&missing, None).expect_err("a missing directory is not a run");
    assert!(err.to_string().contains(&missing.display().to_string()), "{err}");
}
