"""Native code under one roof: the C and C++ sources, their bindings, the one loader
(:mod:`.loader`, switch ``SPACEARM_NATIVE=auto|on|off``) and the registry pairing every
reference function with its native twin (:mod:`.registry`).

This layer imports nothing else of spacearm; the Python classes that use a native function
live beside their reference implementation, in that reference's layer.
"""
