#!/usr/bin/env bash
# Builds the web page into OUT (default web/dist): the Rust module for wasm32 (profile `web`),
# its JavaScript glue (wasm-bindgen-cli, at the version web/Cargo.toml pins), the page's own
# files (web/www) and the shipped agents. Then `flapai serve OUT` serves it on this machine.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-web/dist}"
pinned="$(sed -n 's/^wasm-bindgen = "=\(.*\)"/\1/p' web/Cargo.toml)"

if ! rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown; then
    echo "the wasm32 target is missing: rustup target add wasm32-unknown-unknown" >&2
    exit 1
fi
have="$(wasm-bindgen --version 2>/dev/null | awk '{print $2}' || true)"
if [ "$have" != "$pinned" ]; then
    echo "wasm-bindgen-cli $pinned is needed (found: ${have:-none}):" >&2
    echo "  cargo install wasm-bindgen-cli --version $pinned" >&2
    exit 1
fi

# WebAssembly's 128-bit SIMD (every current browser has it), for the wasm32 target only.
export CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUSTFLAGS="-C target-feature=+simd128"
cargo build --profile web -p flapai-web --target wasm32-unknown-unknown
target="${CARGO_TARGET_DIR:-target}"
rm -rf "$out"
mkdir -p "$out/pkg" "$out/agents"
# Binaryen's optimizer, where it is installed (Debian: binaryen), shrinks the module by a third.
# It runs before wasm-bindgen: Debian's version mangles the table wasm-bindgen adds.
wasm="$target/wasm32-unknown-unknown/web/flapai_web.wasm"
if command -v wasm-opt >/dev/null; then
    wasm-opt -Oz --enable-bulk-memory --enable-nontrapping-float-to-int --enable-sign-ext \
        --enable-mutable-globals --enable-multivalue "$wasm" -o "$wasm.opt.wasm"
    wasm="$wasm.opt.wasm"
else
    echo "wasm-opt not found (apt-get install binaryen): the module is left as rustc wrote it" >&2
fi
wasm-bindgen --target web --no-typescript --out-dir "$out/pkg" --out-name flapai_web "$wasm"
cp web/www/* "$out/"

# The shipped agents, as `flapai export` wrote them: NAME, folder, a few words.
agents=(
    "solved|checkpoints/pretrained/solved|--preset solved, seed 0: a table that never dies (mean 10000 on the protocol)"
    "ffnn|checkpoints/pretrained/ffnn|--preset ffnn, seed 4: the FFNN 3-50-20-2 on the features (mean 10000)"
    "cnn|checkpoints/pretrained/cnn|--preset cnn, seed 37: the paper's CNN on 2 frames of pixels, pooled by 2 (mean 6383.62)"
)
index="["
for a in "${agents[@]}"; do
    IFS='|' read -r name dir about <<<"$a"
    ckpts=("$dir"/checkpoints/*.ckpt)
    if [ "${#ckpts[@]}" != 1 ]; then
        echo "$dir: expected one checkpoint (an exported agent), found ${#ckpts[@]}" >&2
        exit 1
    fi
    mkdir -p "$out/agents/$name"
    cp "$dir/config.json" "$out/agents/$name/config.json"
    cp "${ckpts[0]}" "$out/agents/$name/agent.ckpt"
    index+="$([ "$index" = "[" ] || echo ,){\"name\":\"$name\",\"about\":\"$about\",\"from\":\"$dir\"}"
done
echo "$index]" > "$out/agents/index.json"

# The page's weight: the module and the agents, as they are and gzipped.
weigh() { find "$@" -type f -print0 | xargs -0 cat | wc -c; }
gz() { find "$@" -type f -print0 | xargs -0 cat | gzip -9 | wc -c; }
echo "built $out: wasm $(weigh "$out/pkg" | numfmt --to=iec) ($(gz "$out/pkg" | numfmt --to=iec) gzipped)," \
    "agents $(weigh "$out/agents" | numfmt --to=iec) ($(gz "$out/agents" | numfmt --to=iec) gzipped)," \
    "page files $(weigh "$out"/*.html "$out"/*.js "$out"/*.css | numfmt --to=iec)"
