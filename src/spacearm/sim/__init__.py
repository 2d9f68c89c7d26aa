"""Dynamic simulation: free-floating forward dynamics (:mod:`.dynamics`), computed-torque
control (:mod:`.computed_torque`) and the joint servo (:mod:`.servo`)."""
