# The simulated cell (docs/SIM_CELL.md): `make demo-cell` runs bench/closed_loop.py through ROS
# on the cell's sim time, seeded: a truth robot 10-40 % off the YAML, excitation sent, recorded
# and identified from the bag, then the paper's move and the standard cycle under PID alone and
# under the nominal, identified and truth feedforward. Writes out/cell/ (table, JSON, logs) and
# docs/closed_loop.png; needs the ROS workspace of mk/ros.mk.
CELL_OUT ?= out/cell
CELL_ARGS ?=

.PHONY: demo-cell
demo-cell: $(STAMPS)/core $(STAMPS)/ros ## the loop measured on the simulated cell: out/cell/, docs/closed_loop.png
	$(ROS_ENV) && $(PY) bench/closed_loop.py --out $(CELL_OUT) --plot docs/closed_loop.png \
		$(CELL_ARGS)
