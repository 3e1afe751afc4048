//! TraCI co-simulation: SUMO as a child process, stepped in lock-step with the simulation.
//!
//! [`TraciTraffic::launch`] starts
//! `sumo -n NET -r ROUTES --remote-port P --step-length 0.1 --seed S --no-step-log true
//! --quit-on-end true` on a free loopback port (found by binding port 0), connects with retries,
//! checks the API version, and subscribes to the departed vehicle and person ids. Each
//! [`TrafficSource::step`] runs one SUMO step and subscribes whoever departed in it (a
//! subscription answers with the current values at once), so the agents of step *k* are exactly
//! the road users SUMO has in its *k*-th step — the same set its FCD output writes for time
//! `(k − 1) · step`. Vehicles report position, angle, speed, acceleration, type, length, width and
//! vClass; persons the same without acceleration and vClass.
//!
//! Failures: SUMO exiting (status and the tail of its stderr), a reply not arriving within
//! [`SumoOptions::reply_timeout`], or a malformed reply each end the run with a [`SumoError`].
//! The child is killed when the [`TraciTraffic`] is dropped.

use std::path::PathBuf;
use std::process::Child;
use std::time::Duration;

use super::agents::{kind_of_vclass, AgentTracker, RawState};
use super::install::{find_sumo, SumoInstall};
use super::net::read_roads;
use super::process::{self, StderrTail};
use super::traci::{self, Command, Connection, Reply, SubscriptionResult, Value};
use super::trips::{write_random_trips, TripSpec};
use super::SumoError;
use crate::world::{Agent, AgentKind, TrafficError, TrafficSource};

/// Vehicle variables we subscribe to, in this order.
const VEHICLE_VARS: [u8; 8] = [
    traci::VAR_POSITION,
    traci::VAR_ANGLE,
    traci::VAR_SPEED,
    traci::VAR_ACCELERATION,
    traci::VAR_TYPE,
    traci::VAR_LENGTH,
    traci::VAR_WIDTH,
    traci::VAR_VEHICLECLASS,
];
/// Person variables we subscribe to.
const PERSON_VARS: [u8; 6] = [
    traci::VAR_POSITION,
    traci::VAR_ANGLE,
    traci::VAR_SPEED,
    traci::VAR_TYPE,
    traci::VAR_LENGTH,
    traci::VAR_WIDTH,
];

/// How to run SUMO.
#[derive(Clone, Debug)]
pub struct SumoOptions {
    /// The network (`-n`).
    pub net: PathBuf,
    /// Route files (`-r`); when empty, random trips are generated from [`SumoOptions::trips`].
    pub routes: Vec<PathBuf>,
    /// What to generate when no route file is given.
    pub trips: TripSpec,
    /// Seed for SUMO (`--seed`) and for generated trips.
    pub seed: u64,
    /// SUMO step, seconds (`--step-length`); the simulation's tick must equal it.
    pub step_s: f64,
    /// How long to wait for each TraCI reply.
    pub reply_timeout: Duration,
    /// How long to retry connecting after the start.
    pub connect_timeout: Duration,
    /// Extra SUMO arguments (e.g. `--fcd-output trace.xml`).
    pub extra_args: Vec<String>,
    /// The installation; `None` runs [`find_sumo`].
    pub install: Option<SumoInstall>,
    /// Where generated trips are written; `None` uses a fresh directory under the system temp
    /// directory, removed on drop.
    pub work_dir: Option<PathBuf>,
}

impl SumoOptions {
    /// Defaults for `net`: generated trips ([`TripSpec::default`]), seed 1, 0.1 s steps, a 10 s
    /// reply timeout, and 30 s to accept the connection (SUMO may load a large network first;
    /// a SUMO that exits meanwhile is reported at once).
    pub fn new(net: impl Into<PathBuf>) -> Self {
        SumoOptions {
            net: net.into(),
            routes: Vec::new(),
            trips: TripSpec::default(),
            seed: 1,
            step_s: 0.1,
            reply_timeout: Duration::from_secs(10),
            connect_timeout: Duration::from_secs(30),
            extra_args: Vec::new(),
            install: None,
            work_dir: None,
        }
    }
}

/// SUMO over TraCI as a [`TrafficSource`].
pub struct TraciTraffic {
    child: Child,
    conn: Connection,
    stderr: StderrTail,
    tracker: AgentTracker,
    step_s: f64,
    reply_timeout: Duration,
    steps: u64,
    version: String,
    temp_dir: Option<PathBuf>,
}

impl TraciTraffic {
    /// Start SUMO and connect to it.
    pub fn launch(opts: &SumoOptions) -> Result<TraciTraffic, SumoError> {
        let install = match &opts.install {
            Some(i) => i.clone(),
            None => find_sumo()?,
        };
        process::require_file(&opts.net)?;
        for r in &opts.routes {
            process::require_file(r)?;
        }
        let (routes, temp_dir) = routes_for(opts)?;
        let port = process::free_port()?;
        let mut args: Vec<String> = vec![
            "-n".into(),
            opts.net.display().to_string(),
            "-r".into(),
            routes
                .iter()
                .map(|r| r.display().to_string())
                .collect::<Vec<_>>()
                .join(","),
            "--remote-port".into(),
            port.to_string(),
            "--step-length".into(),
            opts.step_s.to_string(),
            "--seed".into(),
            opts.seed.to_string(),
            "--no-step-log".into(),
            "true".into(),
            "--quit-on-end".into(),
            "true".into(),
        ];
        if opts.routes.is_empty() {
            args.extend(["--ignore-route-errors".into(), "true".into()]);
        }
        args.extend(opts.extra_args.iter().cloned());
        let (mut child, stderr) = process::spawn(&install, &args)?;
        let stream = match process::connect(&mut child, port, opts.connect_timeout, &stderr) {
            Ok(s) => s,
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(e);
            }
        };
        stream
            .set_read_timeout(Some(opts.reply_timeout))
            .map_err(|source| SumoError::Socket {
                command: "setup".into(),
                source,
            })?;
        let mut traffic = TraciTraffic {
            child,
            conn: Connection::new(stream),
            stderr,
            tracker: AgentTracker::default(),
            step_s: opts.step_s,
            reply_timeout: opts.reply_timeout,
            steps: 0,
            version: String::new(),
            temp_dir,
        };
        traffic.handshake()?;
        Ok(traffic)
    }

    /// The SUMO process id (to watch it, or to stop it from outside).
    pub fn sumo_pid(&self) -> u32 {
        self.child.id()
    }

    /// SUMO's version string from `getVersion`, e.g. `SUMO 1.28.0`.
    pub fn sumo_version(&self) -> &str {
        &self.version
    }

    fn handshake(&mut self) -> Result<(), SumoError> {
        let reply = self.exchange(
            &[Command::bare(traci::CMD_GETVERSION)],
            traci::CMD_GETVERSION,
        )?;
        let mut r = Reply::new(&reply, traci::CMD_GETVERSION);
        r.status(traci::CMD_GETVERSION)?;
        r.command_length()?;
        let id = r.u8("getVersion response id")?;
        if id != traci::CMD_GETVERSION {
            return Err(r.malformed(format!("response id 0x{id:02x}, expected 0x00")));
        }
        let api = r.i32("API version")?;
        self.version = r.string("version string")?;
        if api < 20 {
            return Err(SumoError::Refused {
                command: "getVersion (0x00)".into(),
                message: format!(
                    "TraCI API {api} ({}) is older than the API 20 we speak (SUMO ≥ 1.14)",
                    self.version
                ),
            });
        }
        let sub = Command::subscribe(
            traci::CMD_SUBSCRIBE_SIM_VARIABLE,
            "",
            &[
                traci::VAR_DEPARTED_VEHICLES_IDS,
                traci::VAR_DEPARTED_PERSONS_IDS,
            ],
        );
        let reply = self.exchange(&[sub], traci::CMD_SUBSCRIBE_SIM_VARIABLE)?;
        let mut r = Reply::new(&reply, traci::CMD_SUBSCRIBE_SIM_VARIABLE);
        r.status(traci::CMD_SUBSCRIBE_SIM_VARIABLE)?;
        r.subscription()?;
        Ok(())
    }

    /// One exchange; I/O failures become "SUMO exited" (with status and stderr) when the child
    /// has ended, a timeout when it is silent, a socket error otherwise.
    fn exchange(&mut self, commands: &[Command], first: u8) -> Result<Vec<u8>, SumoError> {
        match self.conn.exchange(commands) {
            Ok(bytes) => Ok(bytes.to_vec()),
            Err(e) => Err(process::diagnose(
                &mut self.child,
                &self.stderr,
                e,
                traci::command_name(first),
                self.reply_timeout,
            )),
        }
    }

    /// Run one SUMO step and collect every road user's state.
    fn advance(&mut self) -> Result<Vec<RawState>, SumoError> {
        let reply = self.exchange(&[Command::simulation_step(0.0)], traci::CMD_SIMSTEP)?;
        let mut r = Reply::new(&reply, traci::CMD_SIMSTEP);
        r.status(traci::CMD_SIMSTEP)?;
        let n = r.i32("subscription count")?;
        let mut states = Vec::new();
        let (mut departed_vehicles, mut departed_persons) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let sub = r.subscription()?;
            match sub.response.wrapping_sub(traci::RESPONSE_OFFSET) {
                traci::CMD_SUBSCRIBE_SIM_VARIABLE => {
                    for (var, value) in sub.values {
                        match (var, value) {
                            (traci::VAR_DEPARTED_VEHICLES_IDS, Value::StrList(ids)) => departed_vehicles = ids,
                            (traci::VAR_DEPARTED_PERSONS_IDS, Value::StrList(ids)) => departed_persons = ids,
                            (var, other) => return Err(r.malformed(format!("simulation variable 0x{var:02x} = {other:?}, expected a string list"))),
                        }
                    }
                }
                traci::CMD_SUBSCRIBE_VEHICLE_VARIABLE => {
                    states.extend(raw_state(&sub, false).map_err(|d| r.malformed(d))?)
                }
                _ => states.extend(raw_state(&sub, true).map_err(|d| r.malformed(d))?),
            }
        }
        if r.remaining() != 0 {
            return Err(r.malformed(format!(
                "{} bytes after the last subscription",
                r.remaining()
            )));
        }
        let subscribe: Vec<(u8, Command)> = departed_vehicles
            .iter()
            .map(|v| {
                (
                    traci::CMD_SUBSCRIBE_VEHICLE_VARIABLE,
                    Command::subscribe(traci::CMD_SUBSCRIBE_VEHICLE_VARIABLE, v, &VEHICLE_VARS),
                )
            })
            .chain(departed_persons.iter().map(|p| {
                (
                    traci::CMD_SUBSCRIBE_PERSON_VARIABLE,
                    Command::subscribe(traci::CMD_SUBSCRIBE_PERSON_VARIABLE, p, &PERSON_VARS),
                )
            }))
            .collect();
        if !subscribe.is_empty() {
            let commands: Vec<Command> = subscribe.iter().map(|(_, c)| c.clone()).collect();
            let reply = self.exchange(&commands, subscribe[0].0)?;
            let mut r = Reply::new(&reply, subscribe[0].0);
            for (id, _) in &subscribe {
                r.status(*id)?;
                let sub = r.subscription()?;
                states.extend(
                    raw_state(&sub, *id == traci::CMD_SUBSCRIBE_PERSON_VARIABLE)
                        .map_err(|d| r.malformed(d))?,
                );
            }
        }
        Ok(states)
    }
}

/// The raw state in one vehicle or person subscription result; `None` while the road user is
/// off the road (teleporting, parked off-lane, or riding inside a vehicle): SUMO then reports
/// [`traci::INVALID_DOUBLE`] as its position, and its FCD output omits it too.
fn raw_state(sub: &SubscriptionResult, person: bool) -> Result<Option<RawState>, String> {
    let mut s = RawState {
        person,
        name: sub.object.clone(),
        x: f64::NAN,
        y: f64::NAN,
        angle_deg: f64::NAN,
        speed: f64::NAN,
        acceleration: None,
        kind: if person {
            AgentKind::Pedestrian
        } else {
            AgentKind::Car
        },
        length: f64::NAN,
        width: f64::NAN,
    };
    let mut vclass = None;
    for (var, value) in &sub.values {
        match (*var, value) {
            (traci::VAR_POSITION, Value::Position(x, y)) => (s.x, s.y) = (*x, *y),
            (traci::VAR_ANGLE, Value::Double(v)) => s.angle_deg = *v,
            (traci::VAR_SPEED, Value::Double(v)) => s.speed = *v,
            (traci::VAR_ACCELERATION, Value::Double(v)) => s.acceleration = Some(*v),
            (traci::VAR_LENGTH, Value::Double(v)) => s.length = *v,
            (traci::VAR_WIDTH, Value::Double(v)) => s.width = *v,
            (traci::VAR_VEHICLECLASS, Value::Str(c)) => vclass = Some(c.clone()),
            (traci::VAR_TYPE, Value::Str(_)) => {}
            (var, Value::Error(msg)) => {
                return Err(format!(
                    "SUMO could not give variable 0x{var:02x} of `{}`: {msg}",
                    sub.object
                ))
            }
            (var, other) => {
                return Err(format!(
                    "variable 0x{var:02x} of `{}` is {other:?}, not the expected type",
                    sub.object
                ))
            }
        }
    }
    for (name, v) in [
        ("position", s.x),
        ("angle", s.angle_deg),
        ("speed", s.speed),
        ("length", s.length),
        ("width", s.width),
    ] {
        if !v.is_finite() {
            return Err(format!(
                "the subscription of `{}` has no {name}",
                sub.object
            ));
        }
    }
    if s.x <= traci::INVALID_DOUBLE || s.y <= traci::INVALID_DOUBLE {
        return Ok(None);
    }
    if let Some(c) = vclass {
        s.kind = kind_of_vclass(&c);
    }
    Ok(Some(s))
}

impl TrafficSource for TraciTraffic {
    fn step(&mut self, dt_s: f32) -> Result<&[Agent], TrafficError> {
        if (f64::from(dt_s) - self.step_s).abs() > 1e-6 {
            return Err(SumoError::StepMismatch {
                source_name: "TraCI",
                have_s: self.step_s,
                asked_s: f64::from(dt_s),
            }
            .into());
        }
        let states = match self.advance() {
            Ok(states) => states,
            // SUMO quits by itself (exit status 0) when its `--end` is reached.
            Err(SumoError::Exited { .. }) if matches!(self.child.try_wait(), Ok(Some(s)) if s.success()) =>
            {
                return Err(TrafficError::Ended {
                    at_s: self.steps as f64 * self.step_s,
                    reason: "SUMO ended the simulation (exit status 0)".into(),
                });
            }
            Err(e) => return Err(e.into()),
        };
        self.steps += 1;
        Ok(self.tracker.update(states, self.step_s))
    }

    fn describe(&self) -> String {
        format!("sumo-traci {}", self.version.trim_start_matches("SUMO "))
    }
}

/// How long SUMO may take to finish its outputs after `close` before it is killed.
const CLOSE_GRACE: Duration = Duration::from_secs(1);

impl Drop for TraciTraffic {
    /// Ask SUMO to close (it then flushes outputs such as an `--fcd-output`), give it
    /// [`CLOSE_GRACE`], then kill it; always reap the child.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let closed = self
                .conn
                .send_only(&[Command::bare(traci::CMD_CLOSE)])
                .is_ok();
            let start = std::time::Instant::now();
            while closed && start.elapsed() < CLOSE_GRACE {
                if !matches!(self.child.try_wait(), Ok(None)) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
        if let Some(dir) = &self.temp_dir {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// The route files to run, writing random trips when none are given.
fn routes_for(opts: &SumoOptions) -> Result<(Vec<PathBuf>, Option<PathBuf>), SumoError> {
    if !opts.routes.is_empty() {
        return Ok((opts.routes.clone(), None));
    }
    let (dir, temp) = match &opts.work_dir {
        Some(d) => (d.clone(), None),
        None => {
            let d =
                std::env::temp_dir().join(format!("civs-sumo-{}-{}", std::process::id(), unique()));
            (d.clone(), Some(d))
        }
    };
    std::fs::create_dir_all(&dir).map_err(|source| SumoError::Write {
        path: dir.clone(),
        source,
    })?;
    let net = read_roads(&opts.net)?;
    let file = dir.join("civs-trips.rou.xml");
    write_random_trips(&net, &opts.trips, opts.seed, &file)?;
    Ok((vec![file], temp))
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}
