# Runtime demo: a PI loop on a simulated first-order-plus-dead-time process,
# P(s) = 2 e^{-2s} / (10 s + 1), scanned every 0.1 s, with set-point steps.
# Run: softplc run configs/runtime_demo.yaml            (simulated time, 60 s, instant)
#      softplc run configs/runtime_demo.yaml --realtime --speedup 10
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
    outputs: [u]
    programs:
      - {type: setpoint, out: sp, steps: [[0.0, 0.0], [5.0, 1.0], [35.0, 0.5]]}
      # AMIGO PI for Kp=2, T=10, L=2: K ~ 0.15/2 + (0.35 - 20/144)*10/4 ~ 0.60, Ti ~ 7.1 s
      - {type: pid_loop, pv: y, out: u, sp: sp, kp: 0.6, ti: 7.1, umin: -5.0, umax: 5.0}
      - {type: trace, vars: [sp, y, u], file: trace.csv}
  - name: panel
    interval: 0.5
    priority: 1
    outputs: [lamp]
    programs:
      - {type: blink, out: lamp, t_on: 1.0, t_off: 1.0}
      - {type: counter, input: lamp, out: blinks, preset: 1000}
