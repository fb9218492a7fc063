# The tools' own logic: the skip accounting of tools/test, the claims and their table.
pendulum_add_pytest(tools_skips FILE tests/tools/test_skips.py LABELS unit TIMEOUT 60)
pendulum_add_pytest(tools_claims FILE tests/tools/test_claims.py LABELS unit TIMEOUT 60)
# tools/figures: docs/figures.md as the tool wrote it, and a page made from a real run.
pendulum_add_pytest(tools_figures FILE tests/tools/test_figures.py LABELS unit TIMEOUT 120)
# The README as a front page, and every link, tool and man page the documentation names.
pendulum_add_pytest(tools_docs FILE tests/tools/test_docs.py LABELS unit TIMEOUT 60)
# tools/demo's run (lockstep, so sim) and its clean exits.
pendulum_add_pytest(tools_demo FILE tests/tools/test_demo.py LABELS sim TIMEOUT 300)
# tools/bench-latency's run (real time beside cyclictest, about 15 s): reports, never fails on
# the host's timing.
pendulum_add_pytest(tools_bench_latency FILE tests/tools/test_bench_latency.py LABELS bench
                    TIMEOUT 120 SERIAL)
# tools/campaign (Dask): bad specs, a small campaign on a LocalCluster, one on a real scheduler
# and two workers (one killed, then a campaign interrupted and started again), pendulum-pair.
pendulum_add_pytest(tools_campaign FILE tests/tools/test_campaign.py LABELS sim TIMEOUT 400)
# tools/bench-campaign's figures (a campaign's speed, 1 and 2 workers side by side): reports,
# never fails on the host's speed; alone on the two cores.
pendulum_add_pytest(tools_bench_campaign FILE tests/tools/test_bench_campaign.py LABELS bench
                    TIMEOUT 600 SERIAL)
