# scripts/lib.sh — shared by scripts/demo and scripts/test: Debian packages, build directories.

# Everything fesla builds and tests with, from Debian 12's archive only.
BUILD_PACKAGES="gcc libc6-dev pkg-config meson ninja-build libjansson-dev libzmq3-dev libsystemd-dev libhdf5-dev libtiff-dev zlib1g-dev libusb-1.0-0-dev libserialport-dev"
TEST_PACKAGES="libcmocka-dev python3 python3-numpy python3-scipy python3-zmq python3-h5py python3-tifffile hdf5-tools libaravis-dev aravis-tools systemd groff-base chromium chromium-driver python3-selenium"
# The libFuzzer targets (tests/fuzz/): clang and its runtimes (libFuzzer, ASan, UBSan).
FUZZ_PACKAGES="clang libclang-rt-14-dev"

# Install the Debian packages that are missing (apt-get update only when something is).
ensure_packages() {
    local missing=()
    for p in "$@"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    local sudo=""
    [ "$(id -u)" -ne 0 ] && sudo="sudo"
    echo "installing: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    $sudo apt-get update -qq
    $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
}

# Configure (once) and build a build directory with extra meson options.
build() {
    local dir=$1; shift
    [ -f "$dir/build.ninja" ] || meson setup "$dir" "$@" >/dev/null
    meson compile -C "$dir" >/dev/null
}

# The libFuzzer build (tests/fuzz/): clang, ASan and UBSan, only the fuzz suite.
build_fuzz() {
    [ -f build-fuzz/build.ninja ] || CC=clang meson setup build-fuzz -Dfuzz=true \
        -Db_sanitize=address,undefined -Db_lundef=false --buildtype=debugoptimized >/dev/null
    meson compile -C build-fuzz >/dev/null
}
