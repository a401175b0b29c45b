use std::sync::atomic::AtomicBool;
fn main() {
    for p in std::env::args().skip(1) {
        let s = if let Some(r) = p.strip_prefix("random:") {
            let v: Vec<&str> = r.split(':').collect();
            let model = if v[0] == "dynamic" {
                swarm_model::agent::ModelKind::Dynamic
            } else {
                swarm_model::agent::ModelKind::Kinematic
            };
            swarm_scenario::random_starts(model, v[1].parse().unwrap(), v[2].parse().unwrap())
        } else {
            swarm_scenario::load(std::path::Path::new(&p)).expect("load")
        };
        let stop = AtomicBool::new(false);
        let mut dir =
            swarm_world::output::RunDir::create(std::path::Path::new(&format!("/tmp/q/{}", s.name)), &s).unwrap();
        let t0 = std::time::Instant::now();
        let m = swarm_world::run_in_process(&s, &stop, &mut dir).expect("run");
        dir.write_metrics(&m).unwrap();
        println!("{:24} ok={} t={:.1} ttf={:?} rad={:.3} sp={:.2} hd={:.2} hov={:.3} parked={} minsep={:.3} ov={} wall={:.2}s",
          s.name, m.success, m.sim_time_s, m.time_to_formation_s, m.radius_error_max_m, m.spacing_error_max_deg, m.heading_error_max_deg, m.uav_hover_error_m, m.all_parked, m.min_separation_m, m.overlaps, t0.elapsed().as_secs_f64());
    }
}
