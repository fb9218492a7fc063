# The tools' own logic: the skip accounting of tools/test, the mutation check's bug list.
pendulum_add_pytest(tools_skips FILE tests/tools/test_skips.py LABELS unit TIMEOUT 60)
pendulum_add_pytest(tools_claims FILE tests/tools/test_claims.py LABELS unit TIMEOUT 60)
