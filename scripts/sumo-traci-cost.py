#!/usr/bin/env python3
"""What serving a TraCI client costs SUMO itself, by what the client subscribes to.

Runs SUMO on NET and ROUTES (60 s at 0.1 s steps) once per variant, the variants in turn,
REPEATS rounds, and prints each variant's CPU time of the SUMO process (user + system, read from
/proc when the last step is done; 10 ms resolution) as median and range, and its ratio to SUMO
run without TraCI in the same round:

  alone        sumo without --remote-port (its whole process with its close, from rusage)
  steps        TraCI, simulationStep only, nothing subscribed
  position     one edge-context subscription of every vehicle's position
  vehicles     the same with position, angle, speed, acceleration (what civs reads of vehicles)
  civs         vehicles, plus every person's position, angle and speed (what civs subscribes to)
  per-vehicle  one subscription per vehicle as it departs (the four variables), no persons

SUMO simulates in one thread, so its CPU time in a co-simulation bounds the co-simulation's wall
time from below whatever the client does. Public tools only (Linux, for /proc):

  pip install eclipse-sumo==1.28.0 traci==1.28.0
  python3 scripts/sumo-traci-cost.py grid.net.xml routes.rou.xml [REPEATS]

For the traffic civs generates, `civs bench sim --traffic sumo --net NET --vehicles 150
--duration 60 --save-routes routes.rou.xml` writes its routes (and times the co-simulation on
them); or pass your own routes to both.
"""

import os
import resource
import statistics
import subprocess
import sys

import sumo
import traci
import traci.constants as tc

VEHICLE_VARS = [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_ACCELERATION]
PERSON_VARS = [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED]
VARIANTS = ["alone", "steps", "position", "vehicles", "civs", "per-vehicle"]
STEPS = 600


def sumo_command(net, routes):
    binary = os.path.join(sumo.SUMO_HOME, "bin", "sumo")
    return [binary, "-n", net, "-r", routes, "--step-length", "0.1", "--seed", "1",
            "--no-step-log", "true", "--end", str(STEPS / 10), "--ignore-route-errors", "true",
            "--no-warnings", "true"]


def cpu_of(pid):
    """User + system seconds of process `pid` so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def alone(net, routes):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(sumo_command(net, routes), check=True, stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def over_traci(net, routes, variant):
    command = sumo_command(net, routes)
    traci.start(command, stdout=subprocess.DEVNULL)
    # The SUMO child of this process.
    pid = next(int(p) for p in os.listdir("/proc") if p.isdigit() and is_sumo_child(int(p), command[0]))
    edge = traci.edge.getIDList()[0]
    if variant in ("position", "vehicles", "civs"):
        variables = [tc.VAR_POSITION] if variant == "position" else VEHICLE_VARS
        traci.edge.subscribeContext(edge, tc.CMD_GET_VEHICLE_VARIABLE, 1e8, variables)
    if variant == "civs":
        traci.edge.subscribeContext(edge, tc.CMD_GET_PERSON_VARIABLE, 1e8, PERSON_VARS)
    for _ in range(STEPS):
        traci.simulationStep()
        if variant == "per-vehicle":
            for v in traci.simulation.getDepartedIDList():
                traci.vehicle.subscribe(v, VEHICLE_VARS)
    seconds = cpu_of(pid)
    traci.close()
    return seconds


def is_sumo_child(pid, binary):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            if not f.read().startswith(binary.encode()):
                return False
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1]) == os.getpid()
    except OSError:
        return False


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    net, routes = sys.argv[1], sys.argv[2]
    repeats = int(sys.argv[3]) if len(sys.argv) == 4 else 5
    seconds = {v: [] for v in VARIANTS}
    for _ in range(repeats):
        for v in VARIANTS:
            seconds[v].append(alone(net, routes) if v == "alone" else over_traci(net, routes, v))
    print(f"SUMO's CPU time, {STEPS} steps, median (range) of {repeats} rounds, variants in turn;")
    print("the ratio to alone is the median of each round's own ratio")
    for v in VARIANTS:
        s = seconds[v]
        ratios = [x / a for x, a in zip(s, seconds["alone"])]
        print(f"{v:12} {statistics.median(s):.3f} s ({min(s):.3f}-{max(s):.3f})  "
              f"{statistics.median(ratios):.2f}x alone ({min(ratios):.2f}-{max(ratios):.2f})")


if __name__ == "__main__":
    main()
