//! `civs hil` end to end: `civs-obu` processes on loopback decide for some vehicles, every
//! remote decision is checked against the in-process firmware, under each kind of fault, and an
//! OBU killed or silenced mid-run is reported by name while the run goes on.

mod common;

use common::*;

/// 30 ticks of 10 vehicles; the first two vehicles get the two OBUs for the whole run.
#[test]
fn two_obus_decide_thirty_ticks_each_bit_identical_to_the_in_process_firmware() {
    let report = civs_sim::hil::run(&options(2, 10, 30, ""), &mut |_, _| {}).unwrap();
    assert_eq!(report.ticks, 30);
    for o in &report.obus {
        assert_eq!(o.vehicles.len(), 1, "{}", report.describe());
        assert_eq!((o.ticks, o.decisions_checked), (30, 30));
        assert_eq!(o.lost, None);
        let c = o.counters.unwrap();
        // Nothing was refused; every tick was decided.
        assert_eq!((c.rejected(), c.decisions), (0, 30));
    }
    assert_eq!(report.decisions_checked(), 60);
    assert_eq!(report.mismatches(), 0);
}

#[test]
fn corrupted_datagrams_are_each_rejected_by_the_obu_and_decisions_still_match() {
    let report = civs_sim::hil::run(&options(1, 6, 30, "corrupt=0.2"), &mut |_, _| {}).unwrap();
    assert_all_checked_and_equal(&report);
    let o = &report.obus[0];
    let c = o.counters.unwrap();
    assert!(o.injected.corrupted > 0, "{}", report.describe());
    // One bit flipped anywhere in a frame: CRC-32 catches every single-bit error, or the header
    // check does first (magic, version, length). Each corrupted datagram is one rejection.
    assert_eq!(u64::from(c.rejected()), o.injected.corrupted);
    // Rejections are reported with the next decision; those after the last one are not yet.
    assert!(o.reported_rejected_frames <= o.injected.corrupted);
}

#[test]
fn lost_datagrams_leave_ticks_undecided_and_the_obu_says_why() {
    let report = civs_sim::hil::run(&options(1, 6, 30, "loss=0.3"), &mut |_, _| {}).unwrap();
    assert_all_checked_and_equal(&report);
    let o = &report.obus[0];
    let c = o.counters.unwrap();
    assert!(o.injected.lost > 0);
    // A tick is decided only when its EndOfTick arrives after its SensorFrame.
    assert!(u64::from(c.decisions) < o.ticks, "{}", report.describe());
    assert!(c.no_sensor_frame > 0, "{}", report.describe());
    // Every NoSensorFrame / TickMismatch fault reached the host as a Fault message.
    assert_eq!(
        o.reported_faults,
        u64::from(c.no_sensor_frame + c.tick_mismatch),
        "{}",
        report.describe()
    );
}

#[test]
fn duplicated_datagrams_are_decided_once_and_the_repeats_counted() {
    let report = civs_sim::hil::run(&options(1, 6, 30, "dup=0.2"), &mut |_, _| {}).unwrap();
    assert_all_checked_and_equal(&report);
    let o = &report.obus[0];
    let c = o.counters.unwrap();
    assert!(o.injected.duplicated > 0);
    // Nothing lost: every tick is decided once (a repeated EndOfTick finds no open sensor
    // frame, a repeated SensorFrame replaces the empty collection it opened).
    assert_eq!(u64::from(c.decisions), o.ticks);
    assert!(
        c.no_sensor_frame + c.sensor_frames_replaced > 0,
        "{}",
        report.describe()
    );
}

#[test]
fn reordered_datagrams_are_decided_on_what_arrived_and_still_match() {
    let report = civs_sim::hil::run(&options(1, 6, 30, "reorder=0.3"), &mut |_, _| {}).unwrap();
    assert_all_checked_and_equal(&report);
    let o = &report.obus[0];
    assert!(o.injected.reordered > 0);
    assert!(o.decisions_checked > 0);
}

#[test]
fn all_faults_at_once_never_stop_the_obu() {
    let spec = "loss=0.2,dup=0.05,reorder=0.05,corrupt=0.01";
    let mut alive = true;
    let report = civs_sim::hil::run(&options(1, 6, 30, spec), &mut |_, processes| {
        alive &= processes.iter_mut().all(|p| p.is_running());
    })
    .unwrap();
    assert!(alive, "the OBU process exited during the run");
    assert_all_checked_and_equal(&report);
    assert_eq!(report.lost(), Vec::<&str>::new());
}

#[test]
fn a_killed_obu_is_reported_by_name_and_the_run_goes_on_with_the_other() {
    let mut opts = options(2, 10, 30, "");
    opts.timeout = std::time::Duration::from_millis(500);
    let report = civs_sim::hil::run(&opts, &mut |t, processes| {
        if t == 9 {
            processes[1].kill();
        }
    })
    .unwrap();
    assert_eq!(report.ticks, 30);
    let (alive, killed) = (&report.obus[0], &report.obus[1]);
    assert_eq!(
        (alive.ticks, alive.decisions_checked, alive.mismatches),
        (30, 30, 0)
    );
    assert!(killed.name.starts_with("obu-1"), "{}", killed.name);
    // Ticks 0..=9 exchanged; tick 10 found it dead.
    assert_eq!(killed.ticks, 10);
    let why = killed.lost.as_deref().unwrap();
    assert!(why.starts_with("at tick 10:"), "{why}");
    assert_eq!(report.lost().len(), 1);
}

#[test]
fn a_silent_obu_times_out_by_name_and_the_run_goes_on() {
    let mut opts = options(2, 10, 20, "");
    opts.timeout = std::time::Duration::from_millis(300);
    let report = civs_sim::hil::run(&opts, &mut |t, processes| {
        if t == 4 {
            // Stopped, not killed: its socket stays open and nothing answers.
            let pid = processes[0].pid().to_string();
            let stopped = std::process::Command::new("kill")
                .args(["-STOP", &pid])
                .status();
            assert!(stopped.unwrap().success());
        }
    })
    .unwrap();
    assert_eq!(report.ticks, 20);
    let (silent, alive) = (&report.obus[0], &report.obus[1]);
    assert_eq!(silent.ticks, 5);
    let why = silent.lost.as_deref().unwrap();
    assert!(
        why.starts_with("at tick 5:") && why.contains("did not answer within 300 ms"),
        "{why}"
    );
    assert_eq!((alive.ticks, alive.mismatches), (20, 0));
}

#[test]
fn an_obu_running_other_weights_is_caught_and_the_command_would_fail() {
    // The OBU is started by hand on seed-12 random weights; the host checks with seed 13's.
    let dir = std::env::temp_dir();
    let (theirs, ours) = (
        dir.join(format!("civs-hil-theirs-{}.blob", std::process::id())),
        dir.join(format!("civs-hil-ours-{}.blob", std::process::id())),
    );
    std::fs::write(&theirs, civs_model::random_blob(12, 16, false).unwrap()).unwrap();
    std::fs::write(&ours, civs_model::random_blob(13, 16, false).unwrap()).unwrap();
    let obu =
        civs_hil::ObuProcess::spawn(&obu_binary(), &[], "impostor", &theirs, "127.0.0.1:0", &[])
            .unwrap();
    let mut opts = options(0, 6, 10, "");
    opts.connect = vec![obu.addr()];
    opts.config.model = Some(ours.clone());
    let report = civs_sim::hil::run(&opts, &mut |_, _| {}).unwrap();
    let _ = std::fs::remove_file(&theirs);
    let _ = std::fs::remove_file(&ours);
    let o = &report.obus[0];
    assert_eq!(o.decisions_checked, 10);
    // Other weights give other Q-values on every tick: each Decision differs.
    assert!(o.mismatches >= 10, "{}", report.describe());
    assert_eq!(o.mismatch_examples.len(), 5);
    assert!(
        o.mismatch_examples[0].starts_with("tick 0 vehicle "),
        "{}",
        o.mismatch_examples[0]
    );
}

#[test]
fn over_classic_can_and_can_fd_the_obus_decide_bit_identically_even_under_faults() {
    for fd in [false, true] {
        let mut opts = options(2, 8, 20, "loss=0.1,corrupt=0.05,dup=0.05,reorder=0.05");
        opts.transport = civs_sim::hil::Transport::Can;
        opts.can_fd = fd;
        let report = civs_sim::hil::run(&opts, &mut |_, _| {}).unwrap();
        assert_eq!(report.ticks, 20);
        assert_all_checked_and_equal(&report);
        for o in &report.obus {
            assert!(o.addr.starts_with("in-memory bus"), "{}", o.addr);
            assert_eq!(o.ticks, 20, "fd = {fd}: {}", report.describe());
            assert!(o.decisions_checked > 0);
        }
    }
}
