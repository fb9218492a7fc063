# Shared set-up of tools/test and tools/demo: Debian packages, the project virtual environment,
# configure and build. Idempotent: a second run installs nothing and rebuilds only what changed.
# Sourced, not run; expects $PENDULUM_ROOT.

# Each package and why it is here (docs/design.md, "Dependencies and why", says the same).
PENDULUM_APT_PACKAGES=(
  cmake ninja-build gcc g++ pkg-config   # the build
  libeigen3-dev                          # the dense and structured MPC solvers (Eigen shim)
  libglib2.0-dev                         # the static liblcm links against GLib
  libcjson-dev                           # JSON in and out of pendulum-mpc
  googletest libgtest-dev                # unit tests
  clang libclang-rt-14-dev               # libFuzzer runs of the config parser and the decoders
  openjdk-17-jdk-headless                # javac for the lcm-spy type jar
  iproute2                               # private network namespaces for LCM tests
  can-utils                              # candump/cansend for the CAN path
  rt-tests                               # cyclictest, the yardstick for loop timing
  python3-venv                           # the project virtual environment
  dpkg-dev file                          # cpack -G DEB: dpkg-shlibdeps for Depends, file for ELF
  help2man                               # pendulum-web's man page, made from its --help
  man-db groff-base                      # man --warnings: every page renders without a warning
  lintian                                # the package's check (tests/deploy/test_package.py)
  nettle-dev                             # HMAC-SHA256 of the optional message authentication
  chromium chromium-driver               # the web view's tests: a real headless browser (Selenium)
)
# npm fetches the page's chart library (uPlot) from the npm registry: Debian's npm where the
# machine has no npm of its own (a NodeSource nodejs brings one).
command -v npm >/dev/null 2>&1 || PENDULUM_APT_PACKAGES+=(npm)

# The page's chart library, from the npm registry at set-up (never committed), checked against
# the registry's integrity hash of that version, unpacked into .cache/web/vendor/.
PENDULUM_UPLOT_VERSION=1.6.32
PENDULUM_UPLOT_INTEGRITY=sha512-KIMVnG68zvu5XXUbC4LQEPnhwOxBuLyW1AHtpm6IKTXImkbLgkMy+jabjLgSLMasNuGGzQm/ep3tOkyTxpiQIw==

source "$PENDULUM_ROOT/tools/lib/guest/setup.sh"  # the guest kernel for SocketCAN (tools/guest)

pendulum_log() { printf '\033[1m[%s]\033[0m %s\n' "${PENDULUM_TOOL:-setup}" "$*" >&2; }
pendulum_die() { pendulum_log "error: $*"; exit 1; }

pendulum_apt() {
  local missing=() p
  for p in "${PENDULUM_APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  ((${#missing[@]})) || return 0
  pendulum_log "installing Debian packages: ${missing[*]}"
  local sudo=""
  [[ $(id -u) -eq 0 ]] || sudo="sudo"
  $sudo apt-get update -qq || pendulum_die "apt-get update failed"
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" \
    >"$PENDULUM_ROOT/.cache/apt-install.log" 2>&1 \
    || { tail -20 "$PENDULUM_ROOT/.cache/apt-install.log" >&2; pendulum_die "apt-get install failed"; }
}

pendulum_venv() {
  local venv="$PENDULUM_ROOT/.venv" stamp want
  want=$(sha256sum "$PENDULUM_ROOT/requirements.txt" | cut -d' ' -f1)
  stamp="$venv/.requirements.sha256"
  if [[ -x $venv/bin/python && -f $stamp && $(cat "$stamp") == "$want" ]]; then
    return 0
  fi
  pendulum_log "making the project virtual environment .venv (lcm 1.5.3, numpy, matplotlib)"
  [[ -x $venv/bin/python ]] || python3 -m venv "$venv" || pendulum_die "python3 -m venv failed"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$PENDULUM_ROOT/requirements.txt" \
    || pendulum_die "pip install -r requirements.txt failed"
  echo "$want" >"$stamp"
}

# pendulum_build PRESET: configure once, then build (ninja rebuilds only what changed).
pendulum_build() {
  local preset=$1 dir
  dir=$(pendulum_build_dir "$preset")
  if [[ ! -f $dir/CMakeCache.txt ]]; then
    pendulum_log "configuring (preset $preset)"
    cmake --preset "$preset" -S "$PENDULUM_ROOT" >"$PENDULUM_ROOT/.cache/configure-$preset.log" 2>&1 \
      || { cat "$PENDULUM_ROOT/.cache/configure-$preset.log" >&2; pendulum_die "cmake configure failed"; }
  fi
  pendulum_log "building (preset $preset) in ${dir#$PENDULUM_ROOT/}"
  cmake --build "$dir" || pendulum_die "build failed"
}

pendulum_build_dir() {
  case $1 in
    default) echo "$PENDULUM_ROOT/build" ;;
    *) echo "$PENDULUM_ROOT/build-$1" ;;
  esac
}

pendulum_web_assets() {
  local dir="$PENDULUM_ROOT/.cache/web" tgz got
  [[ -f $dir/vendor/.uplot-$PENDULUM_UPLOT_VERSION ]] && return 0
  pendulum_log "fetching uPlot $PENDULUM_UPLOT_VERSION from the npm registry (the web view's charts)"
  rm -rf "$dir" && mkdir -p "$dir/vendor"
  (cd "$dir" && npm pack --silent "uplot@$PENDULUM_UPLOT_VERSION" >"$dir/npm.log" 2>&1) \
    || { cat "$dir/npm.log" >&2; pendulum_die "npm pack uplot@$PENDULUM_UPLOT_VERSION failed"; }
  tgz="$dir/uplot-$PENDULUM_UPLOT_VERSION.tgz"
  got="sha512-$(python3 -c 'import base64, hashlib, sys
print(base64.b64encode(hashlib.sha512(open(sys.argv[1], "rb").read()).digest()).decode())' "$tgz")"
  [[ $got == "$PENDULUM_UPLOT_INTEGRITY" ]] \
    || pendulum_die "uplot-$PENDULUM_UPLOT_VERSION.tgz: integrity $got, not the pinned $PENDULUM_UPLOT_INTEGRITY"
  tar -xzf "$tgz" -C "$dir/vendor" --strip-components=2 package/dist/uPlot.iife.min.js \
    package/dist/uPlot.min.css || pendulum_die "unpacking $tgz failed"
  tar -xzf "$tgz" -C "$dir/vendor" --strip-components=1 package/LICENSE
  mv "$dir/vendor/LICENSE" "$dir/vendor/uPlot.LICENSE"
  touch "$dir/vendor/.uplot-$PENDULUM_UPLOT_VERSION"
}

pendulum_setup() {
  mkdir -p "$PENDULUM_ROOT/.cache"
  pendulum_apt
  pendulum_venv
  pendulum_web_assets
  pendulum_guest_setup
  pendulum_build "$1"
}
