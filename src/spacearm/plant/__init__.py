"""The plant: free-floating forward dynamics (:mod:`.dynamics`, its C++ twin in
:mod:`.dynamics_native`) and the zero-momentum kinematic integration."""
