# Sourced by the setup scripts: installs from a lock file only when the lock changed since the
# last install (a copy of it is kept as the install's stamp), and Debian packages with apt.

# venv_from_lock PYTHON VENV LOCK WHAT: a venv made by PYTHON, with LOCK's packages.
venv_from_lock() {
  local python=$1 venv=$2 lock=$3 what=$4
  if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
  fi
  if ! cmp -s "$lock" "$venv/.installed-lock"; then
    "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$lock"
    cp "$lock" "$venv/.installed-lock"
    echo "setup: $what ready ($venv)"
  fi
}

# npm_from_lock DIR WHAT: DIR/node_modules from DIR/package-lock.json (npm ci, no install
# scripts: the packages' binaries come as platform packages).
npm_from_lock() {
  local dir=$1 what=$2
  if ! command -v npm >/dev/null; then
    echo "setup: npm not found; install Node.js 20+ for $what" >&2
    exit 1
  fi
  if ! cmp -s "$dir/package-lock.json" "$dir/node_modules/.installed-lock" 2>/dev/null; then
    (cd "$dir" && npm ci --silent --no-audit --no-fund --ignore-scripts)
    cp "$dir/package-lock.json" "$dir/node_modules/.installed-lock"
    echo "setup: $what ready ($dir/node_modules)"
  fi
}

# apt_install WHAT MISSING_HINT PKG...: Debian packages with apt-get (through sudo unless root),
# refreshing the package lists once if the first try fails. A machine without apt-get gets the
# hint instead; a failed install is said, not fatal (what needs the packages says so itself).
apt_install() {
  local what=$1 hint=$2
  shift 2
  if ! command -v apt-get >/dev/null; then
    echo "setup: no apt-get: $hint" >&2
    return 0
  fi
  local sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  if $sudo apt-get install -y -qq "$@" >/dev/null 2>&1 \
    || { $sudo apt-get update -qq >/dev/null && $sudo apt-get install -y -qq "$@" >/dev/null; }; then
    echo "setup: $what installed"
  else
    echo "setup: could not install $*; $hint" >&2
  fi
}
