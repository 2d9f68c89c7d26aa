"""The runs: the kinematic run (:mod:`.plan`, its loop :mod:`.kinematic`), the offline dynamic
run (:mod:`.dynamic`) and the three tasks it shares with the real-time executive
(:mod:`.tasks`)."""
