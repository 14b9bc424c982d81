"""Belief tree search (Malmir & Cottrell, IROS 2017), the follow-up method of the paper's
authors: the search itself (`search`), the recurrent policy that imitates it and its loader
(`policy`), and planning a run's policy: the search on its training tracks, then the
imitation (`plan`). `daor plan` and `daor reproduce` run it through
`daor.experiments.planning`, which also records the one-step oracle beside it."""
