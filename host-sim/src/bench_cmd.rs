//! `civs bench sim`: simulated seconds per wall second of one run, and with `--traffic sumo`
//! the co-simulation against SUMO alone and against SUMO over TraCI (its floor), with SUMO's own
//! CPU time in each.

use std::path::Path;

use anyhow::Context;

use crate::config::{RunConfig, TrafficKind};
use crate::console::{machine_description, print_out};
use crate::sim;

/// `civs bench sim` on the run `config` (see the module's doc).
pub(crate) fn bench_sim(
    config: &RunConfig,
    save_routes: Option<&Path>,
    rounds: u32,
) -> anyhow::Result<()> {
    if config.traffic == TrafficKind::Sumo {
        return bench_sumo(config, save_routes, rounds);
    }
    if save_routes.is_some() {
        anyhow::bail!("--save-routes needs --traffic sumo (only a SUMO run generates routes)");
    }
    if rounds != 1 {
        anyhow::bail!(
            "--rounds needs --traffic sumo (run `civs bench sim` again for another round)"
        );
    }
    let result = sim::run(config, &mut |_, _| {})?;
    let r = &result.report;
    let speed = r.sim_seconds / r.wall_seconds.max(1e-9);
    let build = crate::console::build_description();
    let st = &result.stages;
    print_out(&format!(
        "civs bench sim: {} {} vehicles, {}, {} s simulated in {:.3} s wall = {:.1}× real time\n\
         machine: {}; {build}; rayon threads: {}\n\
         stages (wall s; a tick's protocols, channel and metrics run alongside the next tick's \
         traffic and sensing, so they overlap): traffic {:.3}, sensing {:.3}, protocols {:.3}, channel {:.3}, metrics {:.3}\n",
        r.map,
        r.vehicles,
        r.protocol,
        r.sim_seconds,
        r.wall_seconds,
        speed,
        machine_description(),
        rayon::current_num_threads(),
        st.traffic.as_secs_f64(),
        st.sensing.as_secs_f64(),
        st.protocols.as_secs_f64(),
        st.channel.as_secs_f64(),
        st.metrics.as_secs_f64()
    ))
}

/// `civs bench sim --traffic sumo`: on the run's routes (the trips the run would generate,
/// written to a temporary file, without `--routes`), `rounds` rounds of three runs in turn: SUMO
/// alone, SUMO over TraCI (the co-simulation's traffic alone, [`traci_alone`]: its floor) and the
/// co-simulation; their wall times, the co-simulation's ratios to the other two (medians of the
/// rounds' own ratios, so that each compares runs made minutes apart at most), and SUMO's own CPU
/// time in each. Each run is timed whole: SUMO's start, loading the network and routes, every
/// step; for the other two also reading the network and placing the occluders, and SUMO's close.
fn bench_sumo(config: &RunConfig, save_routes: Option<&Path>, rounds: u32) -> anyhow::Result<()> {
    use crate::sumo::{find_sumo, net::read_roads, trips::write_random_trips};
    let net = config
        .net
        .as_deref()
        .context("--traffic sumo needs --net")?;
    let install = find_sumo()?;
    let leftovers = crate::sumo::cleanup::Leftovers::new();
    let mut cosim = config.clone();
    let routes = match &config.routes {
        Some(r) => {
            if save_routes.is_some() {
                // (`--routes` on the command line is refused by clap; this is `routes` from
                // `--config`.)
                anyhow::bail!(
                    "--save-routes writes generated routes, and this run has its own ({}): drop \
                     one of the two",
                    r.display()
                );
            }
            r.clone()
        }
        None => {
            let dir = std::env::temp_dir().join(format!("civs-bench-{}", std::process::id()));
            leftovers
                .create_temp_dir(&dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let info = read_roads(net)?;
            let mut warnings = Vec::new();
            let spec = sim::trip_spec(config, &info, &mut warnings)?;
            for w in &warnings {
                eprintln!("warning: {w}");
            }
            let file = dir.join("civs-trips.rou.xml");
            write_random_trips(&info, &spec, config.seed, &file)?;
            if let Some(to) = save_routes {
                std::fs::copy(&file, to).with_context(|| {
                    format!("cannot write the generated routes to {}", to.display())
                })?;
            }
            // As the run would pass it for its own generated trips.
            cosim
                .sumo_args
                .splice(0..0, ["--ignore-route-errors".to_string(), "true".into()]);
            file
        }
    };
    cosim.routes = Some(routes.clone());
    // SUMO alone runs with the co-simulation's own arguments, less TraCI, to the run's end.
    let opts = sim::sumo_options(&cosim, net);
    let mut args = opts.sumo_args(&opts.routes, None);
    let end_s = (f64::from(config.ticks()) * opts.step_s * 1e6).round() / 1e6;
    args.extend(["--end".into(), end_s.to_string()]);

    let mut samples = Vec::with_capacity(rounds as usize);
    let mut last = None;
    for _ in 0..rounds {
        let (sample, result) = bench_round(&install, &args, &cosim, &leftovers)?;
        samples.push(sample);
        last = Some(result);
    }
    let result = last.context("--rounds must be at least 1")?;
    let r = &result.report;
    let build = crate::console::build_description();
    let users = r.road_users;
    // The median of one figure of the rounds with its unit and, over several rounds, its range.
    let figure = |f: &dyn Fn(&RoundSample) -> f64, digits: usize, unit: &str| {
        let mut v: Vec<f64> = samples.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        let median = v[v.len() / 2] * 0.5 + v[(v.len() - 1) / 2] * 0.5;
        match (v.first(), v.last()) {
            (Some(lo), Some(hi)) if v.len() > 1 => {
                format!("{median:.digits$}{unit} ({lo:.digits$}–{hi:.digits$}{unit})")
            }
            _ => format!("{median:.digits$}{unit}"),
        }
    };
    let rounds_note = if rounds == 1 {
        String::new()
    } else {
        format!("; medians of {rounds} rounds of the three in turn, ratios within each round")
    };
    let sumo_home = match (&install.home, std::env::var_os("SUMO_HOME")) {
        (Some(home), None) => format!("SUMO_HOME={} ", home.display()),
        _ => String::new(),
    };
    let sumo_cpu = if samples.iter().all(|s| s.cpu.is_some()) {
        let cpu = |i: usize| move |s: &RoundSample| s.cpu.map_or(0.0, |c| c[i]);
        let times = |i: usize| move |s: &RoundSample| s.cpu.map_or(0.0, |c| c[i] / c[0].max(1e-9));
        format!(
            "SUMO's own CPU: alone {}; over TraCI {} = {}; in the co-simulation {} = {}\n",
            figure(&cpu(0), 3, " s"),
            figure(&cpu(1), 3, " s"),
            figure(&times(1), 2, "×"),
            figure(&cpu(2), 3, " s"),
            figure(&times(2), 2, "×"),
        )
    } else {
        String::new()
    };
    print_out(&format!(
        "civs bench sim --traffic sumo: {} ({} connected cars, {} others), {}, {} s at 0.1 s steps{rounds_note}\n\
         SUMO alone:      {} wall  ({sumo_home}{} {})\n\
         SUMO over TraCI: {} wall  ({} SUMO alone: SUMO answering the co-simulation's \
         subscriptions while civs only reads the network and the replies; the least the co-simulation can take)\n\
         co-simulation:   {} wall  (civs simulate --traffic sumo on the same routes)\n\
         ratio: {} SUMO alone, {} SUMO over TraCI\n\
         {sumo_cpu}\
         machine: {}; {build}; rayon threads: {}\n\
         co-simulation stages of the last round (wall s, overlapping): waiting for SUMO {:.3}, sensing {:.3}, protocols {:.3}, channel {:.3}, metrics {:.3}\n",
        net.display(),
        users.connected_cars,
        users.cars + users.buses + users.trucks + users.bicycles + users.pedestrians,
        r.protocol,
        r.sim_seconds,
        figure(&|s| s.alone, 3, " s"),
        install.sumo.display(),
        args.join(" "),
        figure(&|s| s.traci, 3, " s"),
        figure(&|s| s.traci / s.alone.max(1e-9), 2, "×"),
        figure(&|s| s.together, 3, " s"),
        figure(&|s| s.together / s.alone.max(1e-9), 2, "×"),
        figure(&|s| s.together / s.traci.max(1e-9), 2, "×"),
        machine_description(),
        rayon::current_num_threads(),
        result.stages.traffic.as_secs_f64(),
        result.stages.sensing.as_secs_f64(),
        result.stages.protocols.as_secs_f64(),
        result.stages.channel.as_secs_f64(),
        result.stages.metrics.as_secs_f64(),
    ))
}

/// One round of `civs bench sim --traffic sumo`: wall seconds of SUMO alone, SUMO over TraCI and
/// the co-simulation, and SUMO's own CPU seconds in each (where the OS reports it).
struct RoundSample {
    alone: f64,
    traci: f64,
    together: f64,
    cpu: Option<[f64; 3]>,
}

/// Runs one round (see [`bench_sumo`]) and returns it with the co-simulation's result. SUMO
/// alone is started as the co-simulation starts SUMO (the same environment: with `SUMO_HOME` set,
/// SUMO validates its XML inputs, which costs it time), each SUMO is reaped before the next
/// starts, so the CPU time of the children reaped in between is that SUMO's.
fn bench_round(
    install: &crate::sumo::SumoInstall,
    args: &[String],
    cosim: &RunConfig,
    leftovers: &crate::sumo::cleanup::Leftovers,
) -> anyhow::Result<(RoundSample, sim::RunResult)> {
    let cpu_before = reaped_children_cpu();
    let started = std::time::Instant::now();
    let (child, stderr) = crate::sumo::spawn_sumo(install, args, None, leftovers)
        .context("cannot start SUMO alone")?;
    let status = child.wait_polling();
    let alone = started.elapsed().as_secs_f64();
    if !status.is_some_and(|s| s.success()) {
        stderr.wait_closed();
        anyhow::bail!(
            "SUMO alone failed ({}); last lines of its stderr:\n{}",
            status.map_or("no exit status".into(), |s| s.to_string()),
            stderr.text()
        );
    }
    let cpu_alone = reaped_children_cpu();
    let traci = traci_alone(cosim)?;
    let cpu_traci = reaped_children_cpu();
    let started = std::time::Instant::now();
    let world = sim::build_world(cosim)?;
    let result = sim::run_in_world(cosim, &world.map, world.traffic, &mut |_, _| {})?;
    let together = started.elapsed().as_secs_f64();
    let cpu_together = reaped_children_cpu();
    let cpu = match (cpu_before, cpu_alone, cpu_traci, cpu_together) {
        (Some(b), Some(a), Some(t), Some(c)) => Some([a - b, t - a, c - t]),
        _ => None,
    };
    Ok((
        RoundSample {
            alone,
            traci,
            together,
            cpu,
        },
        result,
    ))
}

/// The co-simulation's traffic alone: SUMO started as the run starts it, with the run's
/// subscriptions, stepped through the run's ticks by the reader thread, each tick's road users
/// taken and dropped, then closed. Wall seconds, timed whole as the co-simulation is (from
/// reading the network and placing its occluders to SUMO's close). SUMO computes and sends the
/// same state as in the co-simulation and civs does only what it must to receive it, so this is
/// the least the co-simulation can take, whatever civs does per tick.
fn traci_alone(cosim: &RunConfig) -> anyhow::Result<f64> {
    let started = std::time::Instant::now();
    let mut world = sim::build_world(cosim).context("SUMO over TraCI")?;
    for tick in 0..cosim.ticks() {
        match world.traffic.step(crate::TICK_S as f32) {
            Ok(_) => {}
            Err(crate::world::TrafficError::Ended { .. }) => {
                eprintln!(
                    "note: SUMO over TraCI: the traffic ended after {tick} of {} ticks",
                    cosim.ticks()
                );
                break;
            }
            Err(e) => return Err(e).context("SUMO over TraCI failed"),
        }
    }
    world.traffic.finish();
    drop(world);
    Ok(started.elapsed().as_secs_f64())
}

/// The user and system CPU seconds of this process's children that have been reaped so far
/// (`getrusage(RUSAGE_CHILDREN)`); `None` where that is not available.
fn reaped_children_cpu() -> Option<f64> {
    #[cfg(unix)]
    {
        // SAFETY: `getrusage` only writes the `rusage` it is given, which lives on this stack.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) } != 0 {
            return None;
        }
        let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        Some(seconds(usage.ru_utime) + seconds(usage.ru_stime))
    }
    #[cfg(not(unix))]
    {
        None
    }
}
