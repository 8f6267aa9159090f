"""The reproduction: `safediff reproduce` regenerates the paper's tables and figures and our safety
table into one folder. `driver` runs the grid of cells and writes the tables and figures; each cell
is found again by the key of its settings (`cells`), claimed by one process at a time (`claims`),
and may run as a Ray task (`cluster`); `paper` holds the paper's numbers, `report` the page that
shows everything.

Nothing is re-exported here: the evaluation records a cell's settings (`cells`), so this package
must import without pulling in the driver.
"""
