"""What a run publishes: the run log (:mod:`.runlog`), the bus layout (:mod:`.bus`) and the
MCAP recording (:mod:`.mcap`)."""
