# The main demo with the Structured Text blocks: the PID and the Autotuner are the compiled
# function_blocks/st/sources/pid.st and autotuner.st (blocks: st) instead of the Python
# blocks; everything else as configs/double_tank.yaml, and the same tuning comes out
# (python benchmarks/st_equivalence.py --demo compares the two).
#
#   softplc run configs/double_tank_st.yaml --out out/demo_st
#   softplc run configs/double_tank_st.yaml --realtime --speedup 50     (on the wall clock)
#
# A PI controls the lower tank's level at 15 cm with cautious commissioning parameters.
# The session validates them (setpoint step +1 cm, then an extra outflow of 4 cm³/s),
# runs the next-generation relay experiment (Rel2Ch0: two switches; measured on
# this plant Rel2Ch0 60 s against the classic's 84 s, Rel2Ch2 — the paper's most accurate,
# SOTD ν-gap 0.0005 against Rel2Ch0's 0.013 — 115 s against 90 s; set design: Rel2Ch2 for
# the better model), hands the log to the identification worker process, applies the suggested
# AMIGO PI bumplessly, validates again, then does the same with the classic relay
# autotuner as the baseline, and writes the report (--out DIR).
runtime:
  clock: sim
  duration: 6000.0          # upper bound; the session stops itself when it is done
  seed: 1
  handoff: process          # identification runs in a worker process
image:
  - {name: level, type: REAL, direction: input, initial: 0.0}
  - {name: level_upper, type: REAL, direction: input, initial: 0.0}
  - {name: pump, type: REAL, direction: output, initial: 0.0, safe: 0.0}
  - {name: load_flow, type: REAL, direction: output, initial: 0.0, safe: 0.0}
io:
  - type: sim_plant
    plant:
      type: double_tank
      operating_level: 0.15      # m
      noise_sigma: 0.0005        # m (0.5 mm level-sensor noise)
    inputs: {level: level_lower, level_upper: level_upper}
    outputs: {pump: u}
    load: load_flow
tasks:
  - name: control
    interval: 0.1
    priority: 0
    overrun: skip
    watchdog: {max_exec_s: 0.05, max_consecutive_overruns: 5}
    outputs: [pump, load_flow]   # driven to their safe values on a fault and at the end
    programs:
      - type: autotune_session
        blocks: st               # PID and Autotuner compiled from the shipped .st sources
        pv: level
        cv: pump
        load: load_flow
        setpoint: 0.15
        pid: {K: 10.0, Ti: 50.0, u_min: 0.0, u_max: 22.0}
        autotune:
          design: Rel2Ch0
          relay_amplitude: 1.0     # V: levels u0 - 2 V / u0 + 1 V
          gamma: 2.0
          noise_samples: 100
          noise_min: 30          # statistical stop of the noise phase from 30 samples
          y_min: 0.02
          y_max: 0.28
          timeout: 1500.0
        apply: auto
        tuning: pi
        tuning_threshold_ms: 2.0   # as configs/double_tank.yaml
        classic: true
        classic_rule: amigo
        validation: {step: 0.01, load: -4.0e-6, window: 300.0, settle: 300.0}
        units: {pv: m, cv: V, load: m3/s}   # for the report's tables and figures
        true_model: auto
