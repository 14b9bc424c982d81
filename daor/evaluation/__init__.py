"""Evaluation of trained runs: test accuracy against the number of actions (`accuracy`,
Table 3) with the policies built by `policy_factory`, in closed loop in the simulator
(`live`), what one move can gain (`ceilings`), statistics over seeds (`statistics`), the
tables (`table`), the evaluation files (`results`, `document`) and a run loaded for all of
them (`trained_run`)."""
