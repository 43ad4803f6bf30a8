# Sourced by scripts/check and scripts/serve: one editable install in .venv, pinned by constraints.txt, made
# again only when pyproject.toml or constraints.txt changed (or more extras are asked for), not at every run.
install_project() {  # $1: the extras, e.g. "dev" or ""
    local py=${PYTHON:-python3} extras=$1 stamp=.venv/.gantry-installed want have
    [ -x .venv/bin/python ] || "$py" -m venv .venv
    want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
    have=$(cat "$stamp" 2>/dev/null || true)
    # what is installed serves if it was made from these files with these extras (dev includes the plain install)
    if [ "$have" = "$want $extras" ] || { [ -z "$extras" ] && [ "${have%% *}" = "$want" ]; }; then
        return 0
    fi
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -c constraints.txt -e ".${extras:+[$extras]}"
    echo "$want $extras" > "$stamp"
}

# the npm packages of package-lock.json (the browser tests' axe-core), again only when the lock file changed
install_npm() {
    local stamp=node_modules/.gantry-installed want
    want=$(sha256sum package-lock.json | cut -d' ' -f1)
    [ "$(cat "$stamp" 2>/dev/null || true)" = "$want" ] && return 0
    npm ci --no-audit --no-fund --silent
    echo "$want" > "$stamp"
}
