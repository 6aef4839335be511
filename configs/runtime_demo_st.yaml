# Runtime demo in Structured Text: configs/pi_loop.st, compiled by softplc (type: st).
# The same as runtime_demo.yaml: a PI loop on a simulated first-order-plus-dead-time process,
# P(s) = 2 e^{-2s} / (10 s + 1), scanned every 0.1 s, with set-point steps.
# Run: softplc run configs/runtime_demo_st.yaml            (simulated time, 60 s, instant)
#      softplc run configs/runtime_demo_st.yaml --realtime --speedup 10
runtime:
  clock: sim
  duration: 60.0
  seed: 1
  handoff: none
image:
  - {name: y, type: REAL, direction: input, initial: 0.0}
  - {name: sp, type: REAL, direction: memory, initial: 0.0}
  - {name: u, type: REAL, direction: output, initial: 0.0, safe: 0.0}
  - {name: lamp, type: BOOL, direction: output, initial: false, safe: false}
  - {name: blinks, type: INT, direction: memory, initial: 0}
io:
  - type: sim_plant
    plant: {type: tf, num: [2.0], den: [10.0, 1.0], delay: 2.0, noise_sigma: 0.005}
    inputs: {y: y}
    outputs: {u: u}
tasks:
  - name: control
    interval: 0.1
    priority: 0
    overrun: skip
    watchdog: {max_exec_s: 0.05, max_consecutive_overruns: 5}
    outputs: [u, lamp]
    programs:
      - {type: setpoint, out: sp, steps: [[0.0, 0.0], [5.0, 1.0], [35.0, 0.5]]}
      # the PI (K = 0.6, Ti = 7.1 s, as runtime_demo.yaml) and the lamp, in ST
      - type: st
        source: pi_loop.st
        block: PiLoop
        inputs: {pv: y, sp: sp, u_start: u}
        outputs: {u: u, lamp: lamp, blinks: blinks}
      - {type: trace, vars: [sp, y, u], file: trace.csv}
