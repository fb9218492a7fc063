# The guest kernel of tools/guest: user-mode-linux from Debian, unpacked (not installed) into
# .cache/uml/, and the two small programs it needs, built from this folder into the same place.
# Sourced by tools/guest and tools/lib/setup.sh; expects $PENDULUM_ROOT and pendulum_log.
# Idempotent: a second run checks three files and prints nothing.

PENDULUM_UML_DIR="$PENDULUM_ROOT/.cache/uml"
PENDULUM_UML_KERNEL="$PENDULUM_UML_DIR/root/usr/bin/linux.uml"

# True when this host's own kernel makes a vcan link (a real target): no guest is needed there.
# Tried in a throw-away network namespace, so nothing is left behind on the host.
pendulum_guest_native_vcan() {
  [[ ${PENDULUM_GUEST:-} == uml ]] && return 1
  [[ ${PENDULUM_GUEST:-} == native ]] && return 0
  [[ $(id -u) -eq 0 ]] || return 1
  command -v modprobe >/dev/null && modprobe -q vcan 2>/dev/null && modprobe -q can_raw 2>/dev/null
  unshare --net -- ip link add dev vcan0 type vcan >/dev/null 2>&1
}

# pendulum_guest_cc OUT SRC [FLAGS...]: builds OUT from SRC when OUT is missing or older.
pendulum_guest_cc() {
  local out=$1 src=$2
  shift 2
  [[ -x $out && $out -nt $src ]] && return 0
  pendulum_log "guest: building ${out#$PENDULUM_ROOT/}"
  cc -O2 -Wall -Wextra -o "$out.tmp" "$src" "$@" || pendulum_die "guest: building $src failed"
  mv -f "$out.tmp" "$out"
}

pendulum_guest_deb() {
  local f
  for f in "$1"/user-mode-linux_*.deb; do
    [[ -f $f ]] && echo "$f"
  done
  return 0
}

pendulum_guest_fetch_kernel() {
  [[ -x $PENDULUM_UML_KERNEL && -d $PENDULUM_UML_DIR/root/usr/lib/uml/modules ]] && return 0
  local deb_dir="$PENDULUM_UML_DIR/deb" deb
  mkdir -p "$deb_dir"
  deb=$(pendulum_guest_deb "$deb_dir")
  if [[ -z $deb ]]; then
    pendulum_log "guest: downloading the user-mode-linux kernel (Debian package, about 41 MB)"
    # apt-get download writes into the current folder; the _apt sandbox cannot, so it runs as root.
    (cd "$deb_dir" && apt-get download -q=2 user-mode-linux 2>"$deb_dir/download.log") \
      || { apt-get update -qq && (cd "$deb_dir" && apt-get download -q=2 user-mode-linux 2>"$deb_dir/download.log"); } \
      || { cat "$deb_dir/download.log" >&2; pendulum_die "guest: apt-get download user-mode-linux failed"; }
    deb=$(pendulum_guest_deb "$deb_dir")
    [[ -n $deb ]] || pendulum_die "guest: apt-get download left no user-mode-linux_*.deb"
  fi
  pendulum_log "guest: unpacking $(basename "$deb") into ${PENDULUM_UML_DIR#$PENDULUM_ROOT/}/root"
  rm -rf "$PENDULUM_UML_DIR/root.tmp"
  dpkg-deb -x "$deb" "$PENDULUM_UML_DIR/root.tmp" || pendulum_die "guest: dpkg-deb -x $deb failed"
  rm -rf "$PENDULUM_UML_DIR/root"
  mv "$PENDULUM_UML_DIR/root.tmp" "$PENDULUM_UML_DIR/root"
}

# The module folder of the unpacked kernel (one version per package).
pendulum_guest_modules() {
  local d
  for d in "$PENDULUM_UML_DIR"/root/usr/lib/uml/modules/*/kernel; do
    [[ -d $d ]] && { echo "$d"; return 0; }
  done
  return 1
}

pendulum_guest_setup() {
  pendulum_guest_native_vcan && return 0
  mkdir -p "$PENDULUM_UML_DIR"
  local src="$PENDULUM_ROOT/tools/lib/guest"
  pendulum_guest_fetch_kernel
  pendulum_guest_cc "$PENDULUM_UML_DIR/xstate_shim.so" "$src/xstate_shim.c" -shared -fPIC -ldl
  pendulum_guest_cc "$PENDULUM_UML_DIR/guest_helper" "$src/guest_helper.c"
}
