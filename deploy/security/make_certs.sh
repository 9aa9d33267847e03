#!/usr/bin/env bash
# Certificates for Zenoh over TLS (`tls = true` in a system file's [security] table):
#   deploy/security/make_certs.sh DIR [HOST ...]
# writes DIR/ca.pem (the authority every service trusts), DIR/router.pem and DIR/router-key.pem (the router's
# certificate, valid for localhost, 127.0.0.1 and each HOST given), and keeps DIR/ca-key.pem to sign more.
# Put DIR under the keystore (DIR = <keystore>/tls); copy ca.pem to the other hosts' keystores.
set -euo pipefail
if [[ $# -lt 1 ]]; then
  echo "usage: $0 DIR [HOST ...]" >&2
  exit 2
fi
command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 1; }
dir=$1
shift
mkdir -p "$dir"
chmod 700 "$dir"
umask 077
days=825  # the longest validity clients accept for a server certificate

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
  if [[ $host =~ ^[0-9.]+$ || $host == *:* ]]; then san+=",IP:$host"; else san+=",DNS:$host"; fi
done

openssl req -x509 -newkey rsa:3072 -nodes -days "$days" -subj "/CN=valet-ca" \
  -keyout "$dir/ca-key.pem" -out "$dir/ca.pem" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
openssl req -newkey rsa:3072 -nodes -subj "/CN=valet-router" \
  -keyout "$dir/router-key.pem" -out "$dir/router.csr" 2>/dev/null
openssl x509 -req -in "$dir/router.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca-key.pem" -CAcreateserial \
  -days "$days" -out "$dir/router.pem" \
  -extfile <(printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n' "$san") 2>/dev/null
rm -f "$dir/router.csr" "$dir/ca.srl"
echo "wrote $dir/ca.pem, $dir/router.pem, $dir/router-key.pem (router names: $san)"
