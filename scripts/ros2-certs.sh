#!/usr/bin/env bash
# Makes the certificates of `vlca bridge zenoh` with mTLS (docs/ros2.md, "Commands off
# loopback: mTLS and access control"), with the openssl CLI. In DIR:
#
#   ca.pem, ca.key          the CA; made once and reused, so a later run only adds clients.
#                           Keep ca.key off the robot and off the operators' machines.
#   bridge.pem, bridge.key  the bridge's certificate (CN vlca-bridge), for --tls-cert and
#                           --tls-key; subjectAltName localhost, 127.0.0.1, ::1 and the
#                           entries of VLCA_BRIDGE_SAN (e.g. "DNS:robot.local,IP:192.168.1.20"),
#                           the names peers connect to. Made when absent.
#   <CN>.pem, <CN>.key      one client certificate per CN (default: operator), for the peers;
#                           the bridge's --command-peer names the CNs that may command.
#
# Usage: scripts/ros2-certs.sh DIR [CN...]   (VLCA_CERT_DAYS: validity, default 365 days)
set -euo pipefail

if [ $# -lt 1 ]; then
  echo "usage: $0 DIR [CN...]" >&2
  exit 2
fi
dir=$1
shift
cns=("$@")
[ ${#cns[@]} -gt 0 ] || cns=(operator)
days=${VLCA_CERT_DAYS:-365}
for cn in "${cns[@]}"; do
  if ! [[ $cn =~ ^[A-Za-z0-9][A-Za-z0-9._-]*$ ]] || [ "$cn" = ca ] || [ "$cn" = bridge ]; then
    echo "$0: CN '$cn': letters, digits, '.', '_' and '-' only, and not 'ca' or 'bridge'" >&2
    exit 2
  fi
done
command -v openssl >/dev/null || { echo "$0: needs the openssl CLI" >&2; exit 1; }

mkdir -p "$dir"
cd "$dir"
umask 077
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# ECDSA P-256 keys, PKCS#8 PEM (what rustls, under Zenoh's TLS link, loads).
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1"; }

# sign NAME CN EXTENSIONS: NAME.pem from a new NAME.key, signed by the CA.
sign() {
  key "$1.key"
  openssl req -new -key "$1.key" -subj "/CN=$2" -out "$tmp/$1.csr"
  printf '%s\n' "$3" >"$tmp/$1.ext"
  openssl x509 -req -in "$tmp/$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial \
    -days "$days" -sha256 -extfile "$tmp/$1.ext" -out "$1.pem" 2>/dev/null
  echo "made $dir/$1.pem and $1.key (CN $2)"
}

if [ ! -f ca.key ] || [ ! -f ca.pem ]; then
  key ca.key
  openssl req -x509 -new -key ca.key -sha256 -days "$days" -subj "/CN=vlca-ros2-ca" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" -out ca.pem
  echo "made $dir/ca.pem and ca.key"
fi

if [ ! -f bridge.key ] || [ ! -f bridge.pem ]; then
  san="DNS:localhost,IP:127.0.0.1,IP:::1${VLCA_BRIDGE_SAN:+,$VLCA_BRIDGE_SAN}"
  # serverAuth for its listeners, clientAuth for the links it opens (--connect tls/...).
  sign bridge vlca-bridge "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=$san"
fi

for cn in "${cns[@]}"; do
  sign "$cn" "$cn" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
done
chmod 644 ./*.pem
