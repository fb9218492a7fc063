# The tools a person runs: tools/demo's run (lockstep, so sim) and its clean exits.
pendulum_add_pytest(tools_demo FILE tests/tools/test_demo.py LABELS sim TIMEOUT 300)
