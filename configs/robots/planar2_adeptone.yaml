# The AdeptOne XL joints 1-2 described by URDF (robots/planar2_adeptone.urdf) instead of the closed
# form: the same arm, actuators and encoders as adeptone_xl.yaml (which this extends); needs
# servostack[urdf].  Used to check the URDF path against the closed form (tests/test_urdf.py).
extends: ../adeptone_xl.yaml
robot:
  name: planar2_adeptone
  model:
    urdf: planar2_adeptone.urdf
