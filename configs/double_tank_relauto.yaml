# The double-tank demo with design RelAuto: stop relaying as soon as the tuning is safe.
#
#   softplc run configs/double_tank_relauto.yaml --out out/relauto
#
# As configs/double_tank.yaml, but the experiment keeps relaying only until the
# identification worker (a separate process, fed through the non-blocking hand-off at every
# checkpoint: each crossing from the second on completes a RelK record) reports the tuning
# certain - the suggested PI keeps M_s <= tuning_threshold_ms on every model of the chosen
# model's uncertainty set (identification.tuning_certainty) - or until auto_time_limit /
# auto_max_switches. That answer is the identification; its AMIGO PI is applied
# bumplessly, validated, and compared with the classic relay autotuner. result.json
# "relauto" and certainty.tuning (and the printed summary) say at which checkpoint the
# tuning was certain and with which worst M_s; the model's nu-gap certainty is reported
# beside it.
#
# Measured (seed 1, 2026-12-25): checkpoint 1 (one switch) is not certain (worst M_s 5.8
# over its set), checkpoint 2 is (worst M_s 1.72; the PI's M_s on the true tank 1.40), so
# the experiment stops at 61 s instead of running to its 120 s time limit; the model's
# nu-gap bound there is 0.080 against a threshold of 0.0076, which no record of this tank
# reaches (the chordal metric in m/V).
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
        tuning_threshold_ms: 2.0   # RelAuto stops when the PI's worst M_s over the model set
                                   # is at most this (the usual upper end of a robust loop)
        classic: true
        classic_rule: amigo
        validation: {step: 0.01, load: -4.0e-6, window: 300.0, settle: 300.0}
        units: {pv: m, cv: V, load: m3/s}   # for the report's tables and figures
        true_model: auto
