"""Hardware-in-the-loop test support shipped with servostack (pytest plugin, fault injection)."""
