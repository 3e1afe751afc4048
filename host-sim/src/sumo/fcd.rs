//! Replay of SUMO `--fcd-output` traces: one `<timestep>` per [`TrafficSource::step`], streamed
//! (an hour of 200 vehicles is gigabytes; only the current timestep is ever in memory).
//!
//! Format (SUMO "FCDOutput"): `<fcd-export><timestep time="…"><vehicle id x y angle type speed
//! [acceleration] …/><person id x y angle type speed …/></timestep>…</fcd-export>`. Timesteps
//! must follow one another every [`FcdOptions::step_s`] (SUMO's `--step-length` without a
//! `--device.fcd.period`); a gap or a different spacing is an error naming the line, not
//! silently resampled. Acceleration is taken from the trace when it was written with
//! `--fcd-output.acceleration`, else from the speed difference. Sizes and classes come from the
//! type id ([`VTypeTable`]); load the scenario's route files into [`FcdOptions::types`] for its
//! own `<vType>`s. Traces written with `--fcd-output.geo` are rejected (lon/lat, not metres).

use std::path::Path;

use quick_xml::events::Event;

use super::agents::{kind_of_vclass, AgentTracker, RawState, VTypeTable};
use super::xml::{Attrs, XmlFile};
use super::SumoError;
use crate::world::{Agent, TrafficError, TrafficSource};

/// How to read a trace.
#[derive(Clone, Debug)]
pub struct FcdOptions {
    /// Spacing of the timesteps, seconds.
    pub step_s: f64,
    /// Vehicle types by id.
    pub types: VTypeTable,
}

impl Default for FcdOptions {
    /// 0.1 s timesteps, SUMO's default types and ours.
    fn default() -> Self {
        FcdOptions {
            step_s: 0.1,
            types: VTypeTable::builtin(),
        }
    }
}

impl FcdOptions {
    /// Defaults plus the `<vType>`s of `route_files`.
    pub fn with_route_files(route_files: &[impl AsRef<Path>]) -> Result<Self, SumoError> {
        let mut opts = FcdOptions::default();
        for f in route_files {
            opts.types.load(f.as_ref())?;
        }
        Ok(opts)
    }
}

/// An FCD trace as a [`TrafficSource`].
pub struct FcdTraffic {
    file: XmlFile,
    opts: FcdOptions,
    tracker: AgentTracker,
    last_time: Option<f64>,
    finished: bool,
    buf: Vec<u8>,
}

impl FcdTraffic {
    /// Open a trace (reads nothing beyond the file's first bytes until the first step).
    pub fn open(path: &Path, opts: &FcdOptions) -> Result<FcdTraffic, SumoError> {
        Ok(FcdTraffic {
            file: XmlFile::open(path)?,
            opts: opts.clone(),
            tracker: AgentTracker::default(),
            last_time: None,
            finished: false,
            buf: Vec::new(),
        })
    }

    /// Time of the last timestep read, seconds.
    pub fn time_s(&self) -> Option<f64> {
        self.last_time
    }

    /// The next timestep's time and states, or `None` at the end of the trace.
    fn next_timestep(&mut self) -> Result<Option<(f64, Vec<RawState>)>, SumoError> {
        let mut current: Option<(f64, Vec<RawState>)> = None;
        loop {
            self.buf.clear();
            let event = self.file.next_event(&mut self.buf)?;
            match event {
                Event::Start(ref e) | Event::Empty(ref e) => {
                    let empty = matches!(event, Event::Empty(_));
                    let attrs = Attrs::of(e, &self.file)?;
                    match (attrs.element.as_str(), current.as_mut()) {
                        ("fcd-export", None) => {}
                        ("timestep", None) => {
                            let time = attrs.num("time", &self.file)?;
                            self.check_spacing(time)?;
                            if empty {
                                return Ok(Some((time, Vec::new())));
                            }
                            current = Some((time, Vec::new()));
                        }
                        ("vehicle" | "person", Some((_, states))) => {
                            states.push(self.raw_state(&attrs)?);
                        }
                        // Containers and any elements SUMO adds inside a road user are not road users.
                        ("container", Some(_)) => {}
                        (other, Some(_)) if other != "timestep" => {}
                        (other, _) => {
                            return Err(self.file.error(format!(
                                "unexpected <{other}> {}",
                                if current.is_some() {
                                    "inside a <timestep>"
                                } else {
                                    "outside a <timestep>"
                                }
                            )));
                        }
                    }
                }
                Event::End(ref e) if e.name().as_ref() == b"timestep" => {
                    return match current {
                        Some(step) => {
                            self.check_unique_ids(&step)?;
                            Ok(Some(step))
                        }
                        None => Err(self.file.error("</timestep> without <timestep>")),
                    };
                }
                Event::End(ref e) if e.name().as_ref() == b"fcd-export" => {
                    self.finished = true;
                    return Ok(None);
                }
                Event::Eof => {
                    return match current {
                        Some((t, _)) => Err(self.file.error(format!(
                            "the file ends inside the timestep at {t:.2} s (truncated trace?)"
                        ))),
                        None if self.last_time.is_none() => Err(self
                            .file
                            .error("no <timestep> in the file: not an FCD trace?")),
                        None => Err(self
                            .file
                            .error("the file ends without </fcd-export> (truncated trace?)")),
                    };
                }
                _ => {}
            }
        }
    }

    /// Two road users of one timestep with one id would be one agent jumping between places
    /// (and counted once): refused, naming the id.
    fn check_unique_ids(&self, (time, states): &(f64, Vec<RawState>)) -> Result<(), SumoError> {
        let mut seen = std::collections::HashSet::with_capacity(states.len());
        for s in states {
            if !seen.insert((s.person, s.name.as_str())) {
                let element = if s.person { "person" } else { "vehicle" };
                let sharing = states
                    .iter()
                    .filter(|o| o.person == s.person && o.name == s.name)
                    .count();
                return Err(self.file.error(format!(
                    "the timestep at {time:.2} s has {sharing} <{element}>s with the id \"{}\": \
                     every road user of a timestep needs an id of its own",
                    s.name
                )));
            }
        }
        Ok(())
    }

    fn check_spacing(&mut self, time: f64) -> Result<(), SumoError> {
        if let Some(prev) = self.last_time {
            let gap = time - prev;
            // Times are written with 2 decimals: allow their rounding.
            if (gap - self.opts.step_s).abs() > 1e-3 {
                return Err(self.file.error(format!(
                    "timesteps at {prev:.2} s and {time:.2} s are {gap:.2} s apart, expected {:.2} s (write the trace with --step-length {} and no --device.fcd.period)",
                    self.opts.step_s, self.opts.step_s
                )));
            }
        }
        self.last_time = Some(time);
        Ok(())
    }

    fn raw_state(&self, attrs: &Attrs) -> Result<RawState, SumoError> {
        let person = attrs.element == "person";
        if attrs.get("x").is_none() && attrs.get("lon").is_some() {
            return Err(self.file.error("positions are lon/lat (written with --fcd-output.geo); write the trace in network coordinates"));
        }
        let type_id = attrs.get("type").unwrap_or(if person {
            "DEFAULT_PEDTYPE"
        } else {
            "DEFAULT_VEHTYPE"
        });
        let vtype = self.opts.types.resolve(type_id, person);
        let kind = if person {
            crate::world::AgentKind::Pedestrian
        } else {
            kind_of_vclass(&vtype.vclass)
        };
        Ok(RawState {
            person,
            name: attrs.req("id", &self.file)?.to_string(),
            x: attrs.num("x", &self.file)?,
            y: attrs.num("y", &self.file)?,
            angle_deg: attrs.num("angle", &self.file)?,
            speed: attrs.num("speed", &self.file)?,
            acceleration: attrs.num_opt("acceleration", &self.file)?,
            kind,
            length: vtype.length,
            width: vtype.width,
        })
    }
}

impl TrafficSource for FcdTraffic {
    fn step(&mut self, dt_s: f32) -> Result<&[Agent], TrafficError> {
        if (f64::from(dt_s) - self.opts.step_s).abs() > 1e-6 {
            return Err(SumoError::StepMismatch {
                source_name: "FCD",
                have_s: self.opts.step_s,
                asked_s: f64::from(dt_s),
            }
            .into());
        }
        if self.finished {
            return Err(self.ended());
        }
        match self.next_timestep()? {
            Some((_, states)) => Ok(self.tracker.update(states, self.opts.step_s)),
            None => Err(self.ended()),
        }
    }

    fn describe(&self) -> String {
        format!("sumo-fcd {}", self.file.path.display())
    }
}

impl FcdTraffic {
    fn ended(&self) -> TrafficError {
        TrafficError::Ended {
            at_s: self.last_time.unwrap_or(0.0),
            reason: format!("end of the FCD trace {}", self.file.path.display()),
        }
    }
}
