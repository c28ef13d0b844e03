# The paper's simulation through a CiA 402 (CANopen) driver in cyclic synchronous torque mode, against
# the emulated CiA 402 drive in process on python-can's `virtual` bus (lockstep: deterministic, the
# same results as driver `sim` up to the per-mille torque quantisation; docs/cia402.md).
#   servostack run configs/cia402_virtual.yaml
#   servostack run configs/paper_simulation.yaml --driver cia402     (the same, all defaults)
extends: paper_simulation.yaml
name: paper_simulation_cia402_virtual
driver:
  name: cia402
  options:
    interface: virtual
    channel: servostack-cia402
    bitrate: 1000000              # for the bus-load figure (the virtual bus has no bit rate)
    node_ids: [1, 2]              # CANopen node per joint
    eds: null                     # EDS/DCF per joint; null: the shipped drivers/cia402/servostack_cia402.eds
    rated_torque_mNm: null        # 0x6076: null reads the drive's (the emulated motors: 75000, 25000)
    heartbeat_ms: 50              # 0x1017 written to each drive...
    heartbeat_timeout_s: 0.12     # ...and a drive silent this long is DRIVE_TIMEOUT
    master_heartbeat_ms: 50       # the master's heartbeat, watched by the drives (0x1016)...
    master_timeout_ms: 150        # ...which react after this per 0x6007
    abort_connection_option: 1    # 0x6007: fault when the master is lost
    quick_stop_option: 6          # 0x605A: quick stop, stay in QUICK STOP ACTIVE
    velocity_every_syncs: 10      # TPDO2 (velocity actual 0x606C) every 10th SYNC: bus load < 50 %
    emulated_drive: true          # run the emulated drive in process
