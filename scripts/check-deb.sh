#!/usr/bin/env bash
# Checks a built irland .deb: its metadata and contents, the binary's architecture, and
# the maintainer scripts installing, upgrading (the user's config kept) and purging in a
# scratch root (`dpkg --root`), without touching this machine's own system.
# Usage: scripts/check-deb.sh PACKAGE.deb ARCH   (ARCH: arm64 or amd64)
set -euo pipefail
deb=$1
arch=$2
fail() { echo "check-deb: $*" >&2; exit 1; }

info=$(dpkg-deb -I "$deb")
grep -q "Architecture: $arch" <<<"$info" || fail "not an $arch package"
for s in postinst prerm postrm conffiles; do grep -qw "$s" <<<"$info" || fail "no $s"; done
[ "$(dpkg-deb -f "$deb" Package)" = irland ] || fail "package name"
dpkg-deb --ctrl-tarfile "$deb" | tar -xO ./conffiles | grep -qx /etc/irland/irland.toml || fail "config is not a conffile"
contents=$(dpkg-deb -c "$deb" | awk '{print $6}')
for f in ./usr/bin/irland ./lib/systemd/system/irland.service ./lib/udev/rules.d/99-irland-pwm.rules \
    ./etc/irland/irland.toml ./usr/share/doc/irland/README.md ./usr/share/doc/irland/docs/safety.md; do
    grep -qx "$f" <<<"$contents" || fail "missing $f"
done

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
dpkg-deb -x "$deb" "$work/x"
# ELF e_machine at offset 18: 0xb7 aarch64, 0x3e x86-64.
machine=$(od -An -tx1 -j18 -N1 "$work/x/usr/bin/irland" | tr -d ' ')
case "$arch" in
arm64) [ "$machine" = b7 ] || fail "usr/bin/irland is not an aarch64 binary (e_machine $machine)" ;;
amd64) [ "$machine" = 3e ] || fail "usr/bin/irland is not an x86-64 binary (e_machine $machine)" ;;
esac
grep -q '^ExecStart=/usr/bin/irland run --config /etc/irland/irland.toml' "$work/x/lib/systemd/system/irland.service" ||
    fail "the unit does not start the packaged binary"

if [ "$(id -u)" != 0 ]; then
    echo "check-deb: contents ok; the scratch-root install needs root (skipped)"
    exit 0
fi
host_sum=$(cat /etc/passwd /etc/group | sha256sum)
root="$work/root"
mkdir -p "$root/etc" "$root/var/lib/dpkg/info" "$root/var/lib/dpkg/updates" "$root/var/lib/dpkg/triggers"
touch "$root/var/lib/dpkg/status" "$root/var/lib/dpkg/available"
printf 'root:x:0:0:root:/root:/bin/sh\n' > "$root/etc/passwd"
printf 'root:x:0:\ndialout:x:20:\n' > "$root/etc/group"
printf 'root:*:19000:0:99999:7:::\n' > "$root/etc/shadow"
printf 'root:*::\ndialout:*::\n' > "$root/etc/gshadow"
# The scratch root has no libc or passwd package: dependencies are forced, their warnings
# kept in a log shown on failure.
dpkg_root() {
    dpkg --root="$root" --force-script-chrootless --force-depends --force-architecture "$@" >>"$work/dpkg.log" 2>&1 ||
        { cat "$work/dpkg.log" >&2; fail "dpkg $*"; }
}
dpkg --root="$root" --add-architecture "$arch" 2>/dev/null || true

dpkg_root -i "$deb"
grep -q '^irland:' "$root/etc/passwd" || fail "postinst made no irland user"
for g in irland i2c gpio; do grep -q "^$g:" "$root/etc/group" || fail "postinst made no $g group"; done
grep -q '^i2c:.*irland' "$root/etc/group" || fail "irland is not in i2c"
grep -q '^dialout:.*irland' "$root/etc/group" || fail "irland is not in dialout"
[ -d "$root/var/lib/irland" ] || fail "no state directory"
[ -L "$root/etc/systemd/system/multi-user.target.wants/irland.service" ] || fail "the unit is not enabled"

# An upgrade (the same package again) keeps the user's edits to the conffile.
echo '# edited by the user' >> "$root/etc/irland/irland.toml"
dpkg_root --force-confold -i "$deb"
grep -q '# edited by the user' "$root/etc/irland/irland.toml" || fail "an upgrade overwrote the user's config"

dpkg_root --purge irland
grep -q '^irland:' "$root/etc/passwd" && fail "purge left the irland user"
grep -q '^i2c:' "$root/etc/group" && fail "purge left the i2c group it created"
grep -q '^dialout:' "$root/etc/group" || fail "purge removed dialout, which it did not create"
[ -e "$root/var/lib/irland" ] && fail "purge left the state directory"
[ -e "$root/etc/irland/irland.toml" ] && fail "purge left the config"
[ -e "$root/etc/systemd/system/multi-user.target.wants/irland.service" ] && fail "purge left the unit enabled"
[ "$(cat /etc/passwd /etc/group | sha256sum)" = "$host_sum" ] || fail "this machine's users or groups changed"
echo "check-deb: $deb ok (contents, $arch binary, install, upgrade keeps the config, purge, host untouched)"
