# DEPLOYMENT: the double-tank autotune on real hardware with an off-the-shelf CANopen
# CiA 401 analog I/O module (node id 5) on SocketCAN can0; the runtime is the NMT master.
# Complete and runnable:
#
#   sudo ip link set can0 type can bitrate 500000 && sudo ip link set can0 up
#   softplc check configs/deploy_socketcan_canopen.yaml     # validate without running
#   softplc run configs/deploy_socketcan_canopen.yaml --out out/plant
#   candump can0                # NMT 000, SYNC 080, TPDO1 185, RPDO1 205, heartbeat 705
#
# At start-up the master sets the module pre-operational, writes its producer heartbeat
# (0x1017) and, with pdo: configure, maps TPDO1 <- 0x6401 (analog inputs) and RPDO1 ->
# 0x6411 (analog outputs), transmission type 1 (synchronous), then starts it (operational)
# and produces SYNC every scan.  A module configured by its vendor tool: pdo: as_configured
# (the mapping of its EDS is taken as is, nothing is written).
#
# What to change:
#   - the module: node_id, eds (the vendor's EDS file, relative to this file; default the
#     shipped cia401_io.eds), the channels (0x6401/0x6411 sub-indices) and the scaling of
#     each channel from the module's INTEGER16 counts to engineering units (read it off the
#     data sheet: often +-32767 <-> the full range, e.g. 0..10 V or 4..20 mA <-> 0..0.3 m);
#   - the adapter (only bus:, passed to can.Bus unchanged):
#       PCAN-USB:  bus: {interface: pcan, channel: PCAN_USBBUS1, bitrate: 500000}
#       Kvaser:    bus: {interface: kvaser, channel: 0, bitrate: 500000}
#       slcan:     bus: {interface: slcan, channel: /dev/ttyACM0, bitrate: 500000}
#     (SocketCAN sets the bitrate with `ip link`.)
# A module that does not answer is loud (WARNING at once, retried every 1 s, inputs stale
# -> sensor fault, summary at the end, exit 4 if it never came up); without can0 the run
# cannot start (exit 3).
runtime:
  clock: realtime
  duration: 7200.0
  seed: 1
  handoff: process
  out: out/plant
image:
  - {name: level, type: REAL, direction: input, initial: 0.0}
  - {name: level_upper, type: REAL, direction: input, initial: 0.0}
  - {name: sensor_fault, type: BOOL, direction: input, initial: true}
  - {name: pump, type: REAL, direction: output, initial: 0.0, safe: 0.0}
io:
  - type: canopen_io
    bus: {interface: socketcan, channel: can0, bitrate: 500000}
    pdo: configure
    sync: true                # SYNC every scan (0x080), after the RPDOs
    heartbeat: {producer_ms: 100, timeout: 0.35}   # module heartbeat; lost for 0.35 s -> fault
    sdo_timeout: 1.0
    sensor_fault: sensor_fault
    safe_on_fault: true       # send the pump's safe value (0 V) while faulted
    nodes:
      - node_id: 5
        eds: cia401_io.eds    # the vendor's EDS here
        inputs:               # 0x6401:1 = lower level, 0x6401:2 = upper level (m)
          - {var: level, channel: 1, scale: {raw: [0, 32767], eng: [0.0, 0.30]},
             timeout: 0.3, range: [-0.01, 0.31]}
          - {var: level_upper, channel: 2, scale: {raw: [0, 32767], eng: [0.0, 0.30]},
             timeout: 0.3}
        outputs:              # 0x6411:1 = pump drive, 0..10 V <-> 0..22 V amplifier input
          - {var: pump, channel: 1, scale: {raw: [0, 32767], eng: [0.0, 22.0]}}
tasks:
  - name: control
    interval: 0.1
    priority: 0
    overrun: skip
    watchdog: {max_exec_s: 0.05, max_consecutive_overruns: 10}
    outputs: [pump]
    programs:
      - type: autotune_session
        pv: level
        cv: pump
        sensor_fault: sensor_fault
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
        apply: auto
        tuning: pi
        classic: true
        validation: {step: 0.01, load: 0.0, window: 300.0, settle: 300.0}
        true_model: null
