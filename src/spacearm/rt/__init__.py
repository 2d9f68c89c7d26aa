"""The real-time simulator: a clock and three periodic task processes over a shared-memory bus
(paper sec. 4.1, Figs. 3 and 6)."""
