//! `muv::output::plot`: every figure of a run directory is written as a real PNG and SVG, with and
//! without a comparison run, and a directory that is not a run is refused with its name.

use std::path::{Path, PathBuf};

use muv::output::plot::{PlotError, plot_run};
use muv::paper::control::ControllerKind;
use muv::sim::{SimConfig, run};

use crate::common::{MUV, Scratch, scenario};

fn sim(dir: &Path, controller: ControllerKind) {
    run(
        &SimConfig {
            overrides: vec!["scenario.duration=20".parse().expect("override")],
            controller,
            out: Some(dir.to_path_buf()),
            quiet: true,
            ..SimConfig::new(scenario("helix"))
        },
        &Default::default(),
    )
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

// ---------------------------------------------------------------------------------------------
// Memory bounded by the pixels, whatever the values: a figure of states near 1e299
// once grew to 24 GB.

/// `muv` with its address space limited to 2 GiB: a figure that needed more fails to allocate
/// and the command aborts, so finishing is the assertion.
fn muv_with_bounded_memory(args: &[&std::ffi::OsStr]) -> std::process::Output {
    use std::os::unix::process::CommandExt;
    let mut cmd = std::process::Command::new(MUV);
    cmd.args(args);
    // SAFETY: setrlimit(2) between fork and exec touches only the child's own limits.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: 2 << 30, rlim_max: 2 << 30 };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.output().expect("start muv")
}

/// A run directory whose recordings hold what a diverging run computes: values growing to
/// 1e308, ±∞ and NaN, in every state and every follower quantity.
#[test]
fn figures_of_huge_and_non_finite_values_use_bounded_memory() {
    use muv::fleet::engine::StateSample;
    use muv::output::record::{read_bin, write_bin};
    use muv::paper::control::FollowerSample;
    let run = Scratch::new("huge-values");
    sim(&run.0, ControllerKind::AfxdoEt);
    // From sample 500 on: growing by a decade a sample to ∞ (as a diverging run does), with
    // NaN, ±∞ and ±1e308 now and then.
    let wild = |k: u64, x: f64| match k % 50 {
        0 => f64::NAN,
        10 => f64::INFINITY,
        20 => f64::NEG_INFINITY,
        30 => 1e308,
        40 => -1e299 * x.signum(),
        _ => x * 10f64.powi((k - 500) as i32),
    };
    let path = run.0.join("states.bin");
    let mut states: Vec<StateSample> = read_bin(&path).unwrap();
    for s in states.iter_mut().filter(|s| s.step > 500) {
        s.eta
            .iter_mut()
            .chain(&mut s.nu)
            .chain(&mut s.eta_dot)
            .chain(&mut s.disturbance)
            .for_each(|x| *x = wild(s.step, *x));
    }
    write_bin(&path, &states).unwrap();
    for id in 1..=4 {
        let path = run.0.join(format!("follower-{id}.bin"));
        let mut samples: Vec<FollowerSample> = read_bin(&path).unwrap();
        for s in samples.iter_mut().filter(|s| s.step > 500) {
            let k = s.step;
            s.eta_tilde
                .iter_mut()
                .chain(&mut s.nu_tilde)
                .chain(&mut s.f_hat)
                .chain(&mut s.tau_bar)
                .for_each(|x| *x = wild(k, *x));
            s.thrust.iter_mut().for_each(|x| *x = wild(k + 1, *x));
            s.gamma_hat = wild(k + 2, s.gamma_hat);
        }
        write_bin(&path, &samples).unwrap();
    }
    let out = muv_with_bounded_memory(&["plot".as_ref(), run.0.as_os_str()]);
    assert!(out.status.success(), "muv plot: {:?} {}", out.status, String::from_utf8_lossy(&out.stderr));
    check_figures(
        &run.0,
        &std::fs::read_dir(run.0.join("figures")).unwrap().map(|e| e.unwrap().path()).collect::<Vec<_>>(),
        &SINGLE,
    );
}

/// The run that once grew without bound (`muv sim … --set scenario.dt=0.5`, which plots):
/// it diverges, says so, draws every figure in bounded memory, and the figures say where.
#[test]
fn a_diverged_run_is_plotted_and_its_figures_say_so() {
    let run = Scratch::new("dt-0.5");
    let helix = scenario("helix");
    let args: [&std::ffi::OsStr; 7] = [
        "sim".as_ref(),
        helix.as_os_str(),
        "--set".as_ref(),
        "scenario.dt=0.5".as_ref(),
        "--quiet".as_ref(),
        "--out".as_ref(),
        run.0.as_os_str(),
    ];
    let out = muv_with_bounded_memory(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("follower 1: pitch θ crossed ±π/2"), "{stderr}");
    let written: Vec<PathBuf> = std::fs::read_dir(run.0.join("figures")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(written.len(), 2 * SINGLE.len(), "every figure is drawn");
    let svg = std::fs::read_to_string(run.0.join("figures/formation-error.svg")).unwrap();
    assert!(svg.contains("DIVERGED at t = 2 s"), "the title does not say the run diverged");
    assert!(svg.contains("diverged: follower 1: pitch θ crossed"), "the legend does not say what diverged");
}

/// Every figure over time marks each thruster fault at its time and its recovery at its end,
/// naming the thrusters (three failing at one sample are one mark); kills and restarts keep
/// their marks; a run without faults has none (its figures are drawn as before: the marks are
/// the only thing faults add).
#[test]
fn figures_mark_thruster_faults_and_their_recoveries() {
    let faulty = Scratch::new("thruster-marks");
    let plan = muv::fleet::fault::FaultPlan {
        thrusters: ["2:1@5=off,until:12", "2:2@5=off", "2:5@5=stuck", "3:4@8=scale:0.5"]
            .iter()
            .map(|f| f.parse().expect("thruster fault"))
            .collect(),
        kills: vec!["4@6".parse().expect("kill")],
        restarts: vec!["4@9".parse().expect("restart")],
        ..Default::default()
    };
    run(
        &SimConfig {
            overrides: vec!["scenario.duration=15".parse().expect("override")],
            out: Some(faulty.0.clone()),
            quiet: true,
            faults: plan,
            ..SimConfig::new(scenario("helix"))
        },
        &Default::default(),
    )
    .expect("simulation");
    plot_run(&faulty.0, None).expect("figures");
    for name in ["position-attitude-errors", "formation-error", "gamma-hat", "inter-event-intervals", "thrusters-f2"] {
        let svg = std::fs::read_to_string(faulty.0.join(format!("figures/{name}.svg"))).unwrap();
        for label in [
            "thruster F2 T1,T2,T5 at 5.00 s",
            "thruster F2 T1 back at 12.00 s",
            "thruster F3 T4 at 8.00 s",
            "kill F4 at 6.00 s",
            "restart F4 at 9.00 s",
        ] {
            assert!(svg.contains(label), "{name}: no `{label}` in the legend");
        }
        assert_eq!(svg.matches("thruster F2 T1,T2,T5 at").count(), 1, "{name}: one mark for three thrusters");
    }
    let plain = Scratch::new("no-faults");
    sim(&plain.0, ControllerKind::AfxdoEt);
    plot_run(&plain.0, None).expect("figures");
    let svg = std::fs::read_to_string(plain.0.join("figures/formation-error.svg")).unwrap();
    assert!(!svg.contains("thruster F") && !svg.contains("kill F"));
}

/// FNV-1a, 64 bits: a checksum of a file's bytes that no library version changes.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3))
}

/// The figures read the recordings as they stream, decimated per pixel column (docs/runtime.md
/// §5): for the default helix they are, byte for byte, the figures drawn from the recordings
/// held whole (these checksums are those of commit 29fc556, before the streaming read). A
/// deliberate change of a figure changes them: update them then, and say why in the commit.
#[test]
fn the_default_helix_draws_the_figures_of_the_whole_recordings() {
    const PNG: [(&str, u64); 15] = [
        ("disturbance-f1.png", 0x85a6_21d9_da84_5ad7),
        ("formation-error.png", 0x2d4b_a951_8ef7_1bdc),
        ("gamma-hat.png", 0xc368_ecd8_7528_1312),
        ("inter-event-intervals.png", 0xf904_8215_0740_5f6b),
        ("position-attitude-errors.png", 0x6187_f0bb_a142_05bb),
        ("thrusters-f1.png", 0x2898_d4bd_e815_a4a2),
        ("thrusters-f2.png", 0xb84d_734c_a6bd_84b9),
        ("thrusters-f3.png", 0x365f_21a1_575b_4ba4),
        ("thrusters-f4.png", 0x31df_ce53_fefb_4300),
        ("trajectory-3d.png", 0x5ced_d238_6a0c_24a5),
        ("trajectory-xy.png", 0x355d_8ad4_6bfc_f1ad),
        ("trajectory-xz.png", 0x0b33_16da_1e56_b6db),
        ("trajectory-yz.png", 0xa009_fb6d_2917_105d),
        ("trigger-counts.png", 0x7595_5d77_a7fa_90da),
        ("velocity-errors.png", 0xa36a_902f_5080_4116),
    ];
    let dir = Scratch::new("helix-150");
    run(&SimConfig { out: Some(dir.0.clone()), quiet: true, ..SimConfig::new(scenario("helix")) }, &Default::default())
        .expect("simulation");
    plot_run(&dir.0, None).expect("figures");
    for (name, sum) in PNG {
        let path = dir.0.join("figures").join(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(fnv1a(&bytes), sum, "{name} is not the figure of the whole recordings");
    }
}
