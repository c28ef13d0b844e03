# The paper's simulation with the D/A through a real Comedi device: the kernel's comedi_test
# (`insmod comedi.ko comedi_num_legacy_minors=1; insmod comedi_test.ko noauto=1`, then attach it:
# tools/comedi_config.py /dev/comedi0 comedi_test; or run everything with tools/comedi-vm).
# comedi_test has no counters: the encoder side is the loopback FIXTURE (AO channel k reads back on
# AI channel k; the simulated plant integrates the voltage read back), docs/comedi.md.
#   servostack run configs/comedi_test.yaml
extends: paper_simulation.yaml
name: paper_simulation_comedi_test
robot:
  dac: {range_V: [-10, 10], bits: 16}       # comedi_test's AO: 16 bits over ±10 V (--driver sim quantises alike)
driver:
  name: comedi
  options:
    device: /dev/comedi0
    ao: {subdevice: 1, channels: [0, 1], ranges: [0, 0], aref: ground}
    encoder:
      source: loopback_fixture      # a test fixture, not the encoder path (that is `source: counter`)
      ai_subdevice: 0
      ai_channels: [0, 1]
      ai_range: 0                   # ±10 V, the AO's range: the read-back code is the written code
      max_readback_error_lsb: 1.0
