//! The controller on its own: the example scenario in one process, the controller linked
//! in as a library (the UAV the thesis's), forms the circle.

use std::path::Path;
use std::sync::atomic::AtomicBool;

#[test]
fn the_example_scenario_forms_in_process() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/controllers/goto-slot.toml");
    let s = swarm_vehicle::scenario::load(&file).expect("scenario");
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

/// A user's controller replays from its recording as the built-in ones do, with its own
/// factory (`swarm_record::replay`): bit for bit for every vehicle, the user radio
/// messages of the consensus included; a changed parameter diverges.
#[test]
fn a_recorded_run_of_the_controller_replays_bit_for_bit_with_its_factory() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/controllers/goto-slot.toml");
    let s = swarm_vehicle::scenario::load(&file).expect("scenario");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("goto-slot-replay-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut rec = swarm_record::Recorder::create(&dir, &s, "in-process", swarm_record::Detail::Full).expect("recorder");
    let m = swarm_world::run_in_process_with(
        &s,
        Box::new(goto_slot::with_thesis_uav),
        &AtomicBool::new(false),
        &mut rec,
    )
    .expect("run");
    assert!(m.success, "{m:?}");
    let path = rec.finish().expect("run.mcap");
    let recording = swarm_record::Recording::open(&path).expect("read");
    let mut user_messages = 0;
    for i in 0..=s.ugvs.len() as u16 {
        let id = swarm_vehicle::model::VehicleId::from_index(i);
        let r = swarm_record::replay(&recording, &s, id, &mut goto_slot::with_thesis_uav).expect("replay");
        assert!(r.identical(), "{r}");
        assert_eq!(r.compared as u64, m.ticks, "{r}");
        user_messages += recording
            .topic(&format!("/vehicle/{}/output", id.name()))
            .iter()
            .filter(|o| String::from_utf8_lossy(&o.data).contains("\"kind\":\"user\""))
            .count();
    }
    assert!(user_messages > 0, "the consensus sent no user message");
    // the controller's speed parameter changed: the replay says where it first differs
    let mut changed = s.clone();
    let c = changed.controllers.get_mut("ugv").expect("[controllers.ugv]");
    c.params.insert("speed_mps".into(), toml::Value::Float(0.31));
    let r = swarm_record::replay(
        &recording,
        &changed,
        swarm_vehicle::model::VehicleId::Ugv(1),
        &mut goto_slot::with_thesis_uav,
    )
    .expect("replay");
    let d = r.divergence.expect("a changed speed diverges");
    assert!(d.field.starts_with("command."), "{d:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
