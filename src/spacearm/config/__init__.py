"""What a user configures: the scenario file (:mod:`.scenario`), parsed and validated at the
edge."""
