# The double-tank demo with design RelAuto: stop relaying as soon as the model is certain.
#
#   softplc run configs/double_tank_relauto.yaml --out out/relauto
#
# As configs/double_tank.yaml, but the experiment keeps relaying only until the
# identification worker (a separate process, fed through the non-blocking hand-off at every
# checkpoint: each crossing from the second on completes a RelK record) reports the model
# certain (the chosen model's 95 % nu-gap bound <= 0.10 x its chordal scale: 0.10 for a
# plant whose |P| crosses 1, about 0.004-0.013 for this tank's 0.03-0.06 m/V, see
# identification.identify.certainty), or until auto_time_limit / auto_max_switches. That
# answer is the identification; its AMIGO PI is applied bumplessly, validated, and
# compared with the classic relay autotuner. result.json "relauto" (and the printed
# summary) says at which checkpoint the model was certain and with which bound.
#
# Measured (seed 1, 2026-12-15): with this demo's 0.5 mm sensor noise the bound is
# 0.0085-0.088 at checkpoints 1-4 against thresholds 0.004-0.013, so the experiment ends
# on its time limit (120 s; classic 64 s) and the whole record is identified (true nu-gap
# 0.020, bound 0.058). An unscaled 0.10 stopped it at checkpoint 1 with an SOTD of a third
# of the true gain and a PI of M_s 2.1 on the true process (BENCHMARKS.md, RelAuto).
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
        pv: level
        cv: pump
        load: load_flow
        setpoint: 0.15
        pid: {K: 10.0, Ti: 50.0, u_min: 0.0, u_max: 22.0}
        autotune:
          design: RelAuto
          auto_time_limit: 120.0   # s: the first crossing after it ends an uncertain experiment
          auto_max_switches: 8     # (about the Rel2Ch2 experiment's 123 s)
          relay_amplitude: 1.0     # V: levels u0 - 2 V / u0 + 1 V
          gamma: 2.0
          noise_samples: 100
          y_min: 0.02
          y_max: 0.28
          timeout: 1500.0
        apply: auto
        tuning: pi
        classic: true
        classic_rule: amigo
        validation: {step: 0.01, load: -4.0e-6, window: 300.0, settle: 300.0}
        units: {pv: m, cv: V, load: m3/s}   # for the report's tables and figures
        true_model: auto
