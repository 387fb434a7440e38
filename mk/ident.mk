# Identification dependencies (requirements/ident.txt): scipy, cvxpy + Clarabel. Adds its stamp
# to SETUP, so `make test` installs them; see docs/IDENTIFICATION.md.
$(STAMPS)/ident: requirements/ident.txt requirements/constraints.txt | $(PY)
	$(PIP) -r requirements/ident.txt
	@mkdir -p $(STAMPS) && touch $@

SETUP += $(STAMPS)/ident

.PHONY: bench-ident
bench-ident: setup ## identification speed benchmark
	$(PY) bench/identification_speed.py
