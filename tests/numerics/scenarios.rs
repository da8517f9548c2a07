//! Both scenarios of the paper, all three controllers, 150 s each, through the library.

use muv::fleet::engine::Engine;
use muv::fleet::scenario::Scenario;
use muv::output::record::RunRecord;
use muv::output::report::{self, Report};
use muv::paper::control::ControllerKind;

use crate::common::scenario;

fn run(name: &str, kind: ControllerKind) -> Report {
    let scenario = Scenario::load(&scenario(name), &[]).unwrap();
    let mut engine = Engine::new(&scenario, kind);
    let mut rec = RunRecord::new(&scenario.follower_ids(), scenario.steps());
    engine.run(&mut rec, |_| {}).unwrap();
    rec.derive_events();
    let info = muv::sim::run_info(
        &scenario,
        kind,
        &muv::output::report::follower_counts(&rec),
        scenario.steps(),
        &Default::default(),
        1.0,
    );
    report::build(&info, &rec)
}

fn check_scenario(name: &str) {
    let et = run(name, ControllerKind::AfxdoEt);
    let tt = run(name, ControllerKind::AfxdoTt);
    let ndo = run(name, ControllerKind::NdoDsc);
    for r in [&et, &tt, &ndo] {
        assert_eq!(r.steps, 15_000);
        for f in &r.followers {
            let e = f.final_formation_error.unwrap();
            assert!(e < 0.01, "{name} {} follower {}: final formation error {e}", r.controller, f.id);
        }
    }
    for ((a, b), c) in et.followers.iter().zip(&ndo.followers).zip(&tt.followers) {
        let (ra, rb) = (a.rms_formation_error_after_20s.unwrap(), b.rms_formation_error_after_20s.unwrap());
        assert!(ra < rb, "{name} follower {}: afxdo-et RMS {ra} is not below ndo-dsc's {rb}", a.id);
        assert!(a.events < c.events, "{name} follower {}: {} events vs {} time-triggered", a.id, a.events, c.events);
        assert_eq!(c.events, 15_000, "afxdo-tt sends one message per sample");
        assert_eq!(b.events, 15_000, "ndo-dsc sends one message per sample");
        assert_eq!(a.messages_sent, a.events);
        assert!(a.savings_pct > 0.0);
    }
}

#[test]
fn helix_all_controllers() {
    check_scenario("helix");
}

#[test]
fn dubins_all_controllers() {
    check_scenario("dubins");
}
