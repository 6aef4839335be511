# DEPLOYMENT: the double-tank autotune on real hardware with an off-the-shelf CANopen
# CiA 401 analog I/O module (node id 5) on SocketCAN can0; the runtime is the NMT master.
# Complete and runnable:
#
#   sudo ip link set can0 type can bitrate 500000 && sudo ip link set can0 up
#   softplc check configs/deploy_socketcan_canopen.yaml     # validate without running
#   softplc run configs/deploy_socketcan_canopen.yaml --out out/plant
#   candump can0     # NMT 000, SYNC 080, TPDO1 185, RPDO1 205, heartbeats 705 and 77F
#
# At start-up the master sets the module pre-operational, checks its identity (0x1000,
# 0x1018 vendor-id and product code against the EDS), writes by SDO and reads back its
# producer heartbeat (0x1017), its consumer heartbeat for the runtime (0x1016: node 127,
# 350 ms), its error behaviour (0x1029: pre-operational) and the pump's error mode / error
# value (0x6443 / 0x6444: the image's safe value, 0 V), with pdo: configure maps TPDO1 <-
# 0x6401 (analog inputs) and RPDO1 -> 0x6411 (analog outputs), transmission type 1
# (synchronous), then starts it (operational).  Every scan sends the outputs and SYNC, and
# every 100 ms the runtime's heartbeat (0x77F): if the runtime hangs, crashes or is killed,
# the module drives the pump to 0 V by itself 350 ms later.  At the end of the run the
# module is stopped (NMT stop).  A module configured by its vendor tool: pdo: as_configured
# (its mapping is read from the module by SDO, nothing is mapped); a vendor DCF: dcf: FILE
# instead of eds: (its values are written at commissioning).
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
# A module that does not answer, or is not the module of its EDS, is loud (WARNING at once,
# retried every 1 s, inputs stale -> sensor fault, summary at the end, exit 4 if it never
# came up); so is a missing can0 (the driver and the bus named, exit 4).  A module lost
# during the run (heartbeat, restart, stop, bus) is a WARNING at once and exit 4.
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
    heartbeat:
      producer_ms: 100        # the module's heartbeat (0x1017)
      timeout: 0.35           # none for 0.35 s -> sensor fault, exit 4
      master_id: 127          # the runtime's heartbeat 0x77F, sent by the scan
      master_ms: 100
      consumer_ms: 350        # the module's consumer time (0x1016): then the pump 0 V
    error_behaviour: pre_operational   # 0x1029:1
    at_stop: stopped          # NMT stop at the end of the run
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
