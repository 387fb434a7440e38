# make test-numerics: the numerics must not depend on the CPU. The identification chain
# (excitation design and its fade, base parameters, consistent fit, held-out prediction), the
# regressor and the engineering root finding, once per OpenBLAS kernel that runs on this CPU
# (one that does not, e.g. SkylakeX without AVX-512, is reported and skipped), once with one
# BLAS thread and once with numpy's SIMD dispatch lowered to its baseline (X86_V2).
# ~3.5 min on 2 cores.
NUMERICS_TESTS := test/test_identification.py test/test_excitation_fade.py test/test_regressor.py \
	test/test_cli_identify.py::test_excite_warns_when_it_returns_its_start \
	test/test_engineering.py::test_max_payload_binds_exactly_and_one_percent_more_violates \
	test/test_engineering.py::test_max_payload_along_a_move \
	test/test_engineering.py::test_fastest_duration_touches_a_limit_and_shorter_violates \
	test/test_engineering.py::test_cycle_is_the_sum_of_its_fastest_segments
# Zen and Haswell are one kernel in numpy's and scipy's OpenBLAS; Prescott runs as Katmai
NUMERICS_KERNELS := Haswell SandyBridge Nehalem Prescott
NUMERICS_NUMPY_OFF := X86_V3 X86_V4 AVX512_ICL AVX512_SPR
# the slowest two that test no more than the others under another CPU (make test runs them)
NUMERICS_SKIP := test/test_identification.py::test_excitation_margins_hold_on_a_grid_finer_than_the_optimization_one \
	test/test_identification.py::test_jittered_gappy_quantized_record_identifies_as_well_as_the_clean_one
NUMERICS_PYTEST := $(PY) -m pytest -x -q -p no:cacheprovider $(NUMERICS_TESTS) \
	$(addprefix --deselect ,$(NUMERICS_SKIP))
NUMERICS_PROBE := import numpy, scipy.linalg; a = numpy.ones((64, 64)); scipy.linalg.svdvals(a @ a)
NUMERICS_SIMD := import numpy._core._multiarray_umath as m; \
	print("numpy SIMD left:", [f for f in m.__cpu_dispatch__ if m.__cpu_features__.get(f)])

.PHONY: test-numerics
test-numerics: setup ## the numerical tests under every BLAS kernel and SIMD level of this CPU
	@set -e; for k in $(NUMERICS_KERNELS); do \
		if OPENBLAS_CORETYPE=$$k $(SHELL) -c '$(PY) -c "$(NUMERICS_PROBE)"; exit $$?' >/dev/null 2>&1; \
		then echo "== OPENBLAS_CORETYPE=$$k"; OPENBLAS_CORETYPE=$$k $(NUMERICS_PYTEST); \
		else echo "== OPENBLAS_CORETYPE=$$k: does not run on this CPU, skipped"; fi; done
	@echo "== OPENBLAS_NUM_THREADS=1"; OPENBLAS_NUM_THREADS=1 $(NUMERICS_PYTEST)
	@echo "== NPY_DISABLE_CPU_FEATURES=\"$(NUMERICS_NUMPY_OFF)\""; \
		NPY_DISABLE_CPU_FEATURES="$(NUMERICS_NUMPY_OFF)" $(PY) -c '$(NUMERICS_SIMD)'; \
		NPY_DISABLE_CPU_FEATURES="$(NUMERICS_NUMPY_OFF)" $(NUMERICS_PYTEST)
