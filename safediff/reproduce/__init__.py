"""The reproduction: `safediff reproduce` regenerates the paper's tables and figures and our safety
table into one folder. `config` says what a reproduction covers; `cache` evaluates each cell once
and keeps it under the key of its settings (`safediff.evaluation.records`), claimed by one process at a time (`claims`),
and may send it to Ray (`cluster`); `tables` and `plots` render Table III, the safety table, Fig. 1
and Fig. 2 from the cells; `paper` holds the paper's numbers, `report` the page that shows
everything, and `driver` runs it all in order (`reproduce`, `check`).

Nothing is re-exported here, and nothing below (`safediff.evaluation`, `safediff.planning`) imports it.
"""
