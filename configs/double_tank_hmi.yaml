# The double-tank session operated from the faceplate (docs/HMI.md), on the wall clock.
#
#   export SOFTPLC_HMI_PASSWORD='a long password'        # the OPC UA / web user "operator"
#   softplc run configs/double_tank_hmi.yaml --out out/hmi
#
# The runtime prints the faceplate's address (http://127.0.0.1:8080/?token=...) and the
# OPC UA endpoint (opc.tcp://127.0.0.1:4840/softplc/, Basic256Sha256 Sign & Encrypt).
# The session validates the commissioning PI, then waits for Start on the faceplate; after
# the experiment and the identification the suggestion waits for Accept or Reject.
runtime:
  clock: realtime
  speedup: 10               # task time runs 10x faster than the wall clock (a demo)
  # rt_priority: 10          # SCHED_FIFO scans: a browser or SCADA client on this machine
  #                          # then cannot delay a scan (BENCHMARKS.md, "Operators attached")
  duration: 20000.0
  seed: 1
  handoff: process
image:
  - {name: level, type: REAL, direction: input, initial: 0.0}
  - {name: level_upper, type: REAL, direction: input, initial: 0.0}
  - {name: pump, type: REAL, direction: output, initial: 0.0, safe: 0.0}
  - {name: load_flow, type: REAL, direction: output, initial: 0.0, safe: 0.0}
  - {name: confirm, type: BOOL, direction: memory, initial: false}
io:
  - type: sim_plant
    plant:
      type: double_tank
      operating_level: 0.15
      noise_sigma: 0.0005
    inputs: {level: level_lower, level_upper: level_upper}
    outputs: {pump: u}
    load: load_flow
  - type: hmi
    host: 127.0.0.1            # the default; anything wider needs TLS in front (docs/HMI.md)
    web: {port: 8080, token: auto}
    opcua: {port: 4840, anonymous: false}
    users:
      operator: {password_env: SOFTPLC_HMI_PASSWORD, role: operator}
    units: {level: m, level_upper: m, pump: V, load_flow: m3/s}
    writable: {confirm: null}
    loops:
      lower_tank:
        program: autotune_session
        limits: {K: [0.5, 200.0], Ti: [5.0, 2000.0], Td: [0.0, 500.0], SP: [0.05, 0.25]}
tasks:
  - name: control
    interval: 0.1
    priority: 0
    overrun: skip
    watchdog: {max_exec_s: 0.05, max_consecutive_overruns: 5}
    outputs: [pump, load_flow]
    programs:
      - type: autotune_session
        pv: level
        cv: pump
        load: load_flow
        confirm: confirm
        setpoint: 0.15
        pid: {K: 10.0, Ti: 50.0, u_min: 0.0, u_max: 22.0}
        autotune:
          design: Rel2Ch2
          relay_amplitude: 1.0
          gamma: 2.0
          noise_samples: 100
          y_min: 0.02
          y_max: 0.28
          timeout: 1500.0
        start: operator
        apply: confirm
        confirm_timeout: 3600.0
        tuning: pi
        classic: false
        validation: {step: 0.01, load: -4.0e-6, window: 200.0, settle: 200.0}
        true_model: auto
