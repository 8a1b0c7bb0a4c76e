#!/usr/bin/env bash
# Makes a private certificate authority and the two certificates Omni's mutual TLS needs
# (configs/zenoh/robot-tls.json5, laptop-tls.json5), with openssl:
#
#   ca.pem              the CA certificate: both sides trust it (root_ca_certificate)
#   ca-key.pem          the CA key: signs certificates; keep it OFF the robot and the laptop
#   robot.pem/-key.pem  the robot's router (listen_certificate / listen_private_key), CN "robot"
#   laptop.pem/-key.pem the laptop's nodes (connect_certificate / connect_private_key), CN "laptop"
#
# Usage: scripts/make-test-certs.sh OUT_DIR [ROBOT_NAME_OR_ADDRESS...]
#   Each extra argument is a name (rb5.local) or an IPv4/IPv6 address (192.168.1.20) the laptop
#   may use to reach the robot: the laptop checks that the robot's certificate names the host
#   it connected to (verify_name_on_connect), so list every name you put in `connect`.
#   robot, robot.local, localhost and 127.0.0.1 are always included.
#
# ECDSA P-256 keys (PKCS#8), SHA-256, TLS 1.3 as Zenoh's rustls requires for mTLS. Valid for
# DAYS days (default 825). Existing files in OUT_DIR are overwritten.
set -euo pipefail

if [ $# -lt 1 ] || [ "${1:-}" = "-h" ] || [ "${1:-}" = "--help" ]; then
  sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
command -v openssl >/dev/null 2>&1 || { echo "make-test-certs: openssl is not installed" >&2; exit 1; }

out=$1
shift
days=${DAYS:-825}
mkdir -p "$out"
cd "$out"
umask 077

sans="DNS:robot,DNS:robot.local,DNS:localhost,IP:127.0.0.1"
for name in "$@"; do
  if [[ $name =~ ^[0-9.]+$ || $name == *:* ]]; then
    sans="$sans,IP:$name"
  else
    sans="$sans,DNS:$name"
  fi
done

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

# The CA: may sign certificates, nothing else.
key ca-key.pem
openssl req -x509 -new -key ca-key.pem -sha256 -days "$days" -out ca.pem \
  -subj "/O=Omni/CN=Omni test CA" \
  -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
  -addext "keyUsage=critical,keyCertSign,cRLSign" \
  -addext "subjectKeyIdentifier=hash"

# sign NAME CN EXTENSIONS: a key and a CA-signed certificate.
sign() {
  local name=$1 cn=$2 ext=$3
  key "$name-key.pem"
  openssl req -new -key "$name-key.pem" -subj "/O=Omni/CN=$cn" -out "$name.csr"
  printf '%b' "$ext" >"$name.ext"
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -sha256 \
    -days "$days" -extfile "$name.ext" -out "$name.pem" 2>/dev/null
  rm -f "$name.csr" "$name.ext"
}

common="basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nauthorityKeyIdentifier=keyid\nsubjectKeyIdentifier=hash\n"
# The robot's router serves TLS (serverAuth); clientAuth too, should it ever dial another router.
sign robot robot "${common}extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=$sans\n"
# The laptop only dials.
sign laptop laptop "${common}extendedKeyUsage=clientAuth\nsubjectAltName=DNS:laptop\n"
rm -f ca.srl

# Certificates are public; keys stay private (umask 077 above).
chmod 644 ca.pem robot.pem laptop.pem
openssl verify -CAfile ca.pem robot.pem laptop.pem >/dev/null
echo "make-test-certs: wrote $(pwd)/{ca,robot,laptop}.pem and their -key.pem (robot names: $sans)"
