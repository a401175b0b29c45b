//! The supervisor's side of a run across hosts (`swarm run --hosts FILE`, cargo feature
//! `hosts`): one Zenoh session connected to every host's `swarm agent`, the run's
//! liveliness token (the agents end the run when it vanishes), a gateway per host beside
//! the world ([`crate::net::gateway`]), the agents' exit reports, and each agent's
//! liveliness: a host whose token vanishes (no keep-alive for the lease) is lost, and its
//! vehicles are cut off from the run.

use crate::cluster::{HostError, Hosts, RemoteHost};
use crate::net::gateway::{Gateway, GatewaySpec};
use crate::net::Session;
use crate::proto::{self, Reply, Request};
use crate::{Host, HostsFile};
use anyhow::{anyhow, bail, Context};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_controller::Mode;
use swarm_model::VehicleId;
use swarm_scenario::Scenario;
use zenoh::Wait;

/// One host's agent.
pub struct Link {
    host: Host,
    session: Session,
    run: Mutex<String>,
    timeout: Duration,
    exits: Mutex<HashMap<u32, i32>>,
    lost: Mutex<Option<String>>,
}

impl Link {
    fn ask(&self, r: &Request) -> anyhow::Result<Reply> {
        if let Some(why) = self.lost() {
            bail!("host {} is lost ({why})", self.host.name);
        }
        match crate::net::ask(&self.session, &self.host.name, r, self.timeout)? {
            Reply::Error { message } => bail!("host {}'s agent: {message}", self.host.name),
            r => Ok(r),
        }
    }
    fn run(&self) -> String {
        self.run.lock().map(|r| r.clone()).unwrap_or_default()
    }
}

impl RemoteHost for Link {
    fn name(&self) -> &str {
        &self.host.name
    }
    fn spawn(&self, id: VehicleId, rejoin: bool) -> Result<u32, HostError> {
        Ok(self.start_vehicle(id, rejoin)?)
    }
    fn signal(&self, id: VehicleId, sig: i32) -> Result<(), HostError> {
        Ok(self.signal_vehicle(id, sig)?)
    }
    fn exit_of(&self, pid: u32) -> Option<i32> {
        self.exits.lock().ok().and_then(|e| e.get(&pid).copied())
    }
    fn lost(&self) -> Option<String> {
        self.lost.lock().ok().and_then(|l| l.clone())
    }
}

impl Link {
    fn start_vehicle(&self, id: VehicleId, rejoin: bool) -> anyhow::Result<u32> {
        match self.ask(&Request::Spawn {
            run: self.run(),
            vehicle: id.name(),
            rejoin,
        })? {
            Reply::Spawned { pid } => Ok(pid),
            r => bail!("host {}'s agent answered {r:?} to a start of {id}", self.host.name),
        }
    }
    fn signal_vehicle(&self, id: VehicleId, sig: i32) -> anyhow::Result<()> {
        self.ask(&Request::Signal {
            run: self.run(),
            vehicle: id.name(),
            signal: sig,
        })
        .map(|_| ())
    }
}

/// Every host of a run.
pub struct Cluster {
    session: Session,
    file: HostsFile,
    links: Vec<Arc<Link>>,
    gateways: Vec<Gateway>,
    reported_lost: Vec<bool>,
    _token: Option<zenoh::liveliness::LivelinessToken>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Cluster {
    /// Connects to every host's agent and checks that it answers and speaks this
    /// protocol; names the first host that does not.
    pub fn connect(file: &HostsFile) -> Result<Self, HostError> {
        Ok(Self::connect_all(file)?)
    }

    fn connect_all(file: &HostsFile) -> anyhow::Result<Self> {
        let endpoints: Vec<String> = file.hosts.iter().map(|h| h.endpoint.clone()).collect();
        let lease = Duration::from_secs_f64(file.lease_s);
        let session = crate::net::open_session(None, &endpoints, lease, None)?;
        let timeout = Duration::from_secs_f64(file.request_timeout_s);
        let mut links = Vec::new();
        for h in &file.hosts {
            // the agent's token says the link is up (the TCP connection may take a moment)
            let key = proto::agent_alive_key(&h.name);
            let until = std::time::Instant::now() + timeout;
            while !crate::net::alive(&session, &key, Duration::from_millis(300))? {
                if std::time::Instant::now() >= until {
                    bail!(
                        "host {} ({}): no swarm agent answered within {:.1} s (is `swarm agent --name {} --listen {}` running there, and the address reachable?)",
                        h.name,
                        h.endpoint,
                        timeout.as_secs_f64(),
                        h.name,
                        h.endpoint
                    );
                }
            }
            let link = Arc::new(Link {
                host: h.clone(),
                session: session.clone(),
                run: Mutex::new(String::new()),
                timeout,
                exits: Mutex::new(HashMap::new()),
                lost: Mutex::new(None),
            });
            match link.ask(&Request::Hello)? {
                Reply::Hello {
                    host,
                    protocol,
                    version,
                    ..
                } => {
                    if host != h.name {
                        bail!("the agent at {} is host {host:?}, not {:?}", h.endpoint, h.name);
                    }
                    if protocol != proto::PROTOCOL {
                        bail!(
                            "host {}'s agent (swarm {version}) speaks protocol {protocol}, this supervisor {}",
                            h.name,
                            proto::PROTOCOL
                        );
                    }
                }
                r => bail!("host {}'s agent answered {r:?} to hello", h.name),
            }
            links.push(link);
        }
        Ok(Self {
            session,
            file: file.clone(),
            reported_lost: vec![false; links.len()],
            links,
            gateways: Vec::new(),
            _token: None,
            _subs: Vec::new(),
        })
    }
}

fn run_id(prefix: &str) -> String {
    prefix.trim_end_matches('_').to_string()
}

impl Hosts for Cluster {
    fn start(&mut self, s: &Scenario, mode: Mode, prefix: &str, tokens: &[swarm_wire::Token]) -> Result<(), HostError> {
        Ok(self.start_run(s, mode, prefix, tokens)?)
    }
    fn host_of(&self, id: VehicleId) -> Option<Arc<dyn RemoteHost>> {
        self.host_of_vehicle(id)
    }
    fn newly_lost(&mut self) -> Vec<(String, String)> {
        self.lost_since()
    }
    fn end(&mut self) -> (Vec<String>, Vec<crate::HostFigures>) {
        self.end_run()
    }
}

impl Cluster {
    fn start_run(
        &mut self,
        s: &Scenario,
        mode: Mode,
        prefix: &str,
        tokens: &[swarm_wire::Token],
    ) -> anyhow::Result<()> {
        let run = run_id(prefix);
        self._token = Some(
            self.session
                .liveliness()
                .declare_token(proto::supervisor_alive_key(&run))
                .wait()
                .map_err(|e| anyhow!("zenoh: {e}"))?,
        );
        for (k, link) in self.links.iter().enumerate() {
            if let Ok(mut r) = link.run.lock() {
                *r = run.clone();
            }
            // exit reports
            let l = link.clone();
            let sub = self
                .session
                .declare_subscriber(proto::exit_key(&run, &link.host.name))
                .callback(move |sample| {
                    if let Ok(r) = proto::parse::<proto::ExitReport>(&sample.payload().to_bytes()) {
                        if let Ok(mut e) = l.exits.lock() {
                            e.insert(r.pid, r.wait_status);
                        }
                    }
                })
                .wait()
                .map_err(|e| anyhow!("zenoh: {e}"))?;
            self._subs.push(sub);
            // the host's liveliness: when its token goes, the host is lost
            let l = link.clone();
            let lease = self.file.lease_s;
            let sub = self
                .session
                .liveliness()
                .declare_subscriber(proto::agent_alive_key(&link.host.name))
                .callback(move |sample| {
                    if sample.kind() == zenoh::sample::SampleKind::Delete {
                        if let Ok(mut lost) = l.lost.lock() {
                            lost.get_or_insert_with(|| {
                                format!(
                                    "host {} unreachable: no keep-alive from its agent for {lease} s",
                                    l.host.name
                                )
                            });
                        }
                    }
                })
                .wait()
                .map_err(|e| anyhow!("zenoh: {e}"))?;
            self._subs.push(sub);
            let _ = k;
            let start = proto::StartRun {
                run: run.clone(),
                host: link.host.name.clone(),
                scenario_toml: s.to_toml(),
                mode: mode.name().to_string(),
                vehicles: link.host.vehicles.clone(),
                little_endian: cfg!(target_endian = "little"),
                wire_sizes: proto::wire_sizes(),
                lease_s: self.file.lease_s,
            };
            match link.ask(&Request::StartRun(start))? {
                Reply::Started => {}
                r => bail!("host {}'s agent answered {r:?} to the run's start", link.host.name),
            }
            let spec = GatewaySpec {
                run: run.clone(),
                host: link.host.name.clone(),
                prefix: prefix.to_string(),
                vehicles: link.host.ids().iter().map(|id| id.index()).collect(),
                tokens: link.host.ids().iter().map(|id| tokens[id.index() as usize]).collect(),
                n_vehicles: s.ugvs.len() + 1,
            };
            let g = Gateway::start(&self.session, spec)
                .with_context(|| format!("the gateway to host {}", link.host.name))?;
            self.gateways.push(g);
        }
        Ok(())
    }

    fn host_of_vehicle(&self, id: VehicleId) -> Option<Arc<dyn RemoteHost>> {
        let h = self.file.host_of(id)?;
        self.links
            .iter()
            .find(|l| l.host.name == h.name)
            .map(|l| l.clone() as Arc<dyn RemoteHost>)
    }

    fn lost_since(&mut self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for (k, l) in self.links.iter().enumerate() {
            if let (false, Some(why)) = (self.reported_lost[k], l.lost()) {
                self.reported_lost[k] = true;
                out.push((l.host.name.clone(), why));
            }
        }
        out
    }

    fn end_run(&mut self) -> (Vec<String>, Vec<crate::HostFigures>) {
        let mut notes = Vec::new();
        let mut figures: Vec<crate::HostFigures> = self.gateways.iter().map(Gateway::figures).collect();
        self.gateways.clear();
        for l in &self.links {
            if l.lost().is_some() {
                notes.push(format!(
                    "host {}: lost; its agent ends the run's processes there when it misses this supervisor",
                    l.host.name
                ));
                continue;
            }
            match l.ask(&Request::EndRun { run: l.run() }) {
                Ok(Reply::Ended {
                    processes,
                    leftovers,
                    input_age_us,
                }) => {
                    if let Some(f) = figures.iter_mut().find(|f| f.host == l.host.name) {
                        f.one_way_same_clock_us = input_age_us;
                    }
                    if let Ok(mut e) = l.exits.lock() {
                        for p in processes {
                            if let Some(ws) = p.wait_status {
                                e.insert(p.pid, ws);
                            }
                        }
                    }
                    notes.extend(leftovers.into_iter().map(|f| format!("host {}: left {f}", l.host.name)));
                }
                Ok(r) => notes.push(format!("host {}: answered {r:?} to the run's end", l.host.name)),
                Err(e) => notes.push(format!("host {}: {e:#}", l.host.name)),
            }
        }
        (notes, figures)
    }
}
