//! The controller on its own: the example scenario in one process, the controller linked
//! in as a library (the UAV the thesis's), forms the circle.

use std::path::Path;
use std::sync::atomic::AtomicBool;

#[test]
fn the_example_scenario_forms_in_process() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/controllers/goto-slot.toml");
    let s = swarm_supervisor::scenario::load(&file).expect("scenario");
    let factory = goto_slot::with_thesis_uav;
    let m = swarm_world::run_in_process_with(
        &s,
        Box::new(factory),
        &AtomicBool::new(false),
        &mut swarm_world::stepper::NullObserver,
    )
    .expect("run");
    assert!(m.success, "{m:?}");
    assert_eq!(m.overlaps, 0);
    // a scenario without room for the consensus message is refused by the controller
    let mut s2 = s.clone();
    s2.radio.user_payload_bytes = 4;
    let e = swarm_world::run_in_process_with(
        &s2,
        Box::new(factory),
        &AtomicBool::new(false),
        &mut swarm_world::stepper::NullObserver,
    )
    .expect_err("refused");
    assert!(e.to_string().contains("user_payload_bytes"), "{e}");
}
