# The web view (pendulum-web, web/), tools/lcm2mcap and the joinable demo.
pendulum_add_pytest(web_unit FILE tests/web/test_web_unit.py LABELS unit TIMEOUT 120)
# A real-time demo with --web, a real headless Chromium, tools/ctl from outside (about 45 s).
pendulum_add_pytest(web_live FILE tests/web/test_web_live.py LABELS system TIMEOUT 240 SERIAL)
# pendulum-web beside a real-time run, one quiet window and one with 100+100 clients, stalled
# clients and bad frames (about 35 s): robustness asserted, latency and compute reported
# (build/web-figures.json); a system test and the web view's benchmark.
pendulum_add_pytest(web_load FILE tests/web/test_web_load.py LABELS "system;bench" TIMEOUT 240 SERIAL)
