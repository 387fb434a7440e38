# Monitoring benchmarks (docs/MONITORING.md); none is part of make test, whose shortened proof
# is test/test_monitoring_cell.py and test/test_monitoring_ros.py.
.PHONY: bench-monitor bench-monitor-ros bench-monitor-cost
bench-monitor: setup ## monitoring proof on the lockstep cell, full (~5 min): out/monitoring
	$(PY) bench/monitoring.py --figure

bench-monitor-ros: $(STAMPS)/core $(STAMPS)/ros ## monitoring proof through ROS on sim_cell, identified through ROS (~10 min)
	$(ROS_ENV) && $(PY) bench/monitoring_ros.py --cycles 14

bench-monitor-cost: $(STAMPS)/core $(STAMPS)/ros ## CPU per /joint_states message of the monitoring
	$(ROS_ENV) && $(PY) bench/monitor_cost.py
