# Deployment: the Debian package's contents (unit).
pendulum_add_pytest(deploy_package FILE tests/deploy/test_package.py LABELS unit TIMEOUT 400)
