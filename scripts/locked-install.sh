# Sourced by the setup scripts: installs from a lock file only when the lock changed since the
# last install (a copy of it is kept as the install's stamp).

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
