# make validate: the MuJoCo, Pinocchio and sympy engines against the Kane core;
# writes docs/VALIDATION.md and docs/validation_fig7.png. Engines come from $(STAMPS)/validate.
.PHONY: validate
validate: setup ## MuJoCo, Pinocchio and sympy against Kane: docs/VALIDATION.md
	$(PY) -m pt1300_dynamics.validation.report
