# The web view (pendulum-web, web/), tools/lcm2mcap and the joinable demo.
pendulum_add_pytest(web_unit FILE tests/web/test_web_unit.py LABELS unit TIMEOUT 120)
# A real-time demo with --web, a real headless Chromium, tools/ctl from outside (about 45 s).
pendulum_add_pytest(web_live FILE tests/web/test_web_live.py LABELS system TIMEOUT 240 SERIAL)
