# The guest kernel that gives these machines SocketCAN (tools/guest): one boot checks CAN, CAN
# tools, real time and LCM inside it; two short boots check that failures come out as failures.
pendulum_add_pytest(guest_kernel FILE tests/system/test_guest.py LABELS system TIMEOUT 300 SERIAL)
# The daemon's unit and the networkd files under a real systemd (PID 1 in the guest), one boot.
pendulum_add_pytest(systemd_unit FILE tests/system/test_systemd_unit.py LABELS system TIMEOUT 400 SERIAL)
