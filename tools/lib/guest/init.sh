#!/bin/bash
# The guest's first process (tools/guest run), or the same network set-up on a host that has vcan
# itself. Reads the job tools/guest wrote into the run folder:
#   job.sh   guest_root, guest_cwd, guest_cmd (array), guest_vxcan (0/1), guest_systemd (0/1),
#            guest_shares (array), guest_modules (the unpacked kernel's module folder), guest_helper
#   env      the caller's environment (export -p)
# and writes back `ready` (set up, the command starts), then `status` (the command's exit status),
# or `error` (why the guest gave up).
#   guest:   init=.../init.sh PENDULUM_GUEST_RUN=RUNDIR  (kernel command line; PID 1)
#   systemd: init.sh --unit RUNDIR  (the command's oneshot unit under systemd as PID 1, see below)
#   native:  init.sh --native RUNDIR  (inside unshare --net; execs the command)
set -u

guest_net_setup() {
  ip link set lo up && ip link set lo multicast on \
    && ip route add 239.0.0.0/8 dev lo src 127.0.0.1 || return 1
  ip link add dev vcan0 type vcan && ip link set vcan0 up || return 1
  if ((guest_vxcan)); then
    ip link add dev vxcan0 type vxcan peer name vxcan1 \
      && ip link set vxcan0 up && ip link set vxcan1 up || return 1
  fi
}

# guest_run_command: runs the job's command with the caller's environment, its output copied to
# the host's stdout and stderr (tty1, tty2), and writes its status into the run folder.
guest_run_command() {
  stty -F "$out" raw -echo && stty -F "$err" raw -echo
  read -r up _ </proc/uptime
  echo "guest: ready after ${up} s (kernel up time)" >"$err"
  : >"$run/ready"
  # The command sees pipes, as it would on the host; two cats copy them to the consoles.
  rm -f /run/guest-out /run/guest-err
  mkfifo /run/guest-out /run/guest-err
  cat /run/guest-out >"$out" & cat_out=$!
  cat /run/guest-err >"$err" & cat_err=$!
  (
    source "$run/env"
    export PENDULUM_IN_GUEST=uml
    cd "$guest_cwd" && exec "${guest_cmd[@]}"
  ) </dev/null >/run/guest-out 2>/run/guest-err
  status=$?
  # A daemon the command left running may hold the pipes open: give the copies 2 s, no more.
  for _ in {1..20}; do
    kill -0 "$cat_out" 2>/dev/null || kill -0 "$cat_err" 2>/dev/null || break
    sleep 0.1
  done
  kill "$cat_out" "$cat_err" 2>/dev/null
  echo "$status" >"$run/status.tmp" && mv "$run/status.tmp" "$run/status"
  sync
}

case ${1:-} in
  --native)
    run=$2
    source "$run/job.sh"
    if ((guest_vxcan)) && command -v modprobe >/dev/null; then modprobe -q vxcan; modprobe -q veth; fi
    guest_net_setup || { echo "guest: the network set-up failed" >&2; exit 125; }
    cd "$guest_cwd" || exit 125
    PENDULUM_IN_GUEST=native exec "${guest_cmd[@]}"
    ;;
  --unit)
    run=$2
    source "$run/job.sh"
    out=/dev/tty1 err=/dev/tty2
    guest_run_command
    exit "$status"
    ;;
esac

run=$PENDULUM_GUEST_RUN
source "$run/job.sh"
out=/dev/tty1 err=/dev/tty2

guest_fail() {
  echo "guest: $*" >"$err"
  echo "$*" >"$run/error.tmp" && mv "$run/error.tmp" "$run/error"
  "$guest_helper" poweroff
}

# The repository first, so that a failure below can be reported into the run folder.
for d in "$guest_root" "${guest_shares[@]}"; do
  mount -t hostfs -o "$d" none "$d" || guest_fail "mounting $d writable (hostfs) failed"
done
# The host root is read-only: everything that must be written gets a tmpfs, as on a fresh boot.
mount -t proc proc /proc && mount -t sysfs sysfs /sys || guest_fail "mounting /proc or /sys failed"
mkdir -p /dev/shm /dev/pts && mount -t devpts devpts /dev/pts || guest_fail "mounting /dev/pts failed"
for d in /tmp /run /var/tmp /dev/shm; do
  mount -t tmpfs -o mode=1777 tmpfs "$d" || guest_fail "mounting tmpfs on $d failed"
done
# A share (or the repository) below one of those is hidden by its fresh tmpfs: mounted again on
# top, or `tools/demo --out /tmp/run` would write into the guest's tmpfs and lose the run.
for d in "$guest_root" "${guest_shares[@]}"; do
  case $d/ in
    /tmp/*|/run/*|/var/tmp/*|/dev/shm/*)
      mkdir -p "$d" && mount -t hostfs -o "$d" none "$d" \
        || guest_fail "mounting $d writable (hostfs) over the fresh tmpfs failed" ;;
  esac
done

m=$guest_modules
mods=("$m/drivers/net/can/dev/can-dev.ko" "$m/net/can/can.ko" "$m/net/can/can-raw.ko"
      "$m/drivers/net/can/vcan.ko")
# --vxcan is for two sides joined by links: the vxcan pair's module and veth's.
((guest_vxcan)) && mods+=("$m/drivers/net/can/vxcan.ko" "$m/drivers/net/veth.ko")
((guest_systemd)) && mods+=("$m/fs/overlayfs/overlay.ko")
"$guest_helper" load "${mods[@]}" 2>"$err" || guest_fail "loading the kernel modules failed"

if ((guest_systemd)); then
  # systemd as PID 1 on an overlay of the read-only host root with a tmpfs upper layer, so that
  # it may write (and a test may install) anything. What makes systemd behave as on a machine:
  # no /.dockerenv and an empty machine-id (else it believes it is in a container), /sys
  # read-only (this host has no udev: networkd would wait for it), fresh /tmp and /var/tmp (else
  # systemd-tmpfiles walks the host's through hostfs). The network is networkd's to set up.
  o=/run/overlay
  mkdir -p $o/upper $o/work $o/root
  mount -t overlay overlay -o lowerdir=/,upperdir=$o/upper,workdir=$o/work $o/root \
    || guest_fail "mounting the overlay root failed"
  r=$o/root
  rm -f $r/.dockerenv
  : >$r/etc/machine-id
  mount -t tmpfs -o mode=1777 tmpfs $r/tmp && mount -t tmpfs -o mode=1777 tmpfs $r/var/tmp \
    && mount -t sysfs -o ro sysfs $r/sys || guest_fail "mounting /tmp, /var/tmp or /sys failed"
  # The shares after the fresh /tmp and /var/tmp, which would hide one below them.
  for d in "$guest_root" "${guest_shares[@]}"; do
    mkdir -p "$r$d" && mount -t hostfs -o "$d" none "$r$d" \
      || guest_fail "mounting $d writable in the overlay failed"
  done
  # The command as a oneshot unit whose end powers the guest off, pulled in by a target of its
  # own (not multi-user.target: the host's enabled services have no business here).
  cat >$r/etc/systemd/system/pendulum-guest-command.service <<UNIT
[Unit]
Description=tools/guest run --systemd: the command
After=basic.target
SuccessAction=poweroff-force
FailureAction=poweroff-force
[Service]
Type=oneshot
ExecStart=$guest_root/tools/lib/guest/init.sh --unit $run
TimeoutStartSec=infinity
UNIT
  cat >$r/etc/systemd/system/pendulum-guest.target <<UNIT
[Unit]
Description=tools/guest run --systemd
Requires=basic.target pendulum-guest-command.service
After=basic.target
UNIT
  cd $r && mount --move . / || guest_fail "moving the overlay onto / failed"
  exec chroot . /lib/systemd/systemd --unit=pendulum-guest.target
fi

guest_net_setup 2>"$err" || guest_fail "the network set-up (lo, vcan0) failed"
# The project's LCM URL asks for 8 MiB socket buffers; the guest kernel allows 416 KiB, and a
# recorder in Python that falls behind for a moment would lose messages.
echo 8388608 >/proc/sys/net/core/rmem_max || guest_fail "raising net.core.rmem_max failed"
guest_run_command
"$guest_helper" poweroff
