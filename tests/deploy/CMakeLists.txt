# Deployment: the Debian package's contents (unit), two hosts joined by a veth pair (system),
# the paper's figures from a run and the replay of a recorded run (sim).
pendulum_add_pytest(deploy_package FILE tests/deploy/test_package.py LABELS unit TIMEOUT 600)
pendulum_add_pytest(deploy_two_hosts FILE tests/deploy/test_two_hosts.py LABELS system TIMEOUT 300 SERIAL)
pendulum_add_pytest(deploy_plots FILE tests/deploy/test_plots.py LABELS sim TIMEOUT 1600)
pendulum_add_pytest(deploy_replay FILE tests/deploy/test_replay.py LABELS sim TIMEOUT 300)
