# The paper's simulation over CAN, embedded: python-can's in-process `virtual` bus with the simulated
# drive serviced in the control loop's own thread (lockstep, deterministic: the same results as
# driver `sim`).  servostack run configs/virtual.yaml
extends: paper_simulation.yaml
name: paper_simulation_can_virtual
driver:
  name: can
  options:
    interface: virtual
    channel: servostack
    bitrate: 1000000              # used for the bus-load figure (the virtual bus has no bit rate)
    node_ids: [1, 2]              # drive node per joint: ids node << 5 | command
    simulated_drive: true         # run the simulated drive in process
    feedback_timeout_s: 0.002     # feedback deadline per tick
    missed_ticks_fault: 3         # consecutive stale ticks of a joint before DRIVE_TIMEOUT
    presence_timeout_s: 1.0       # heartbeat wait at open
    watchdog_s: 0.05              # drive command watchdog set at enable...
    watchdog_max_s: 0.1           # ...and read back: enable is refused if off or above this
    drive_watchdog_s: 0.1         # the simulated drive's power-on watchdog
    send_retries: 3
