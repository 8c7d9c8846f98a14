#!/usr/bin/env bash
# Make a private CA and one certificate per identity, for zenoh TLS and mutual TLS.
#
#   deploy/make-certs.sh [-d DIR] [-s SAN]... NAME...
#
# NAME is the certificate's common name, which the zenoh access-control rules match
# (`cert_common_names`): a vehicle id for each car, `advisor` for the server, `operator` for the
# operator console, `router` for a zenohd. Each certificate also names NAME itself and every -s SAN
# (a host name or an IP address) as subject alternative names: a side connecting to
# `tls/HOST:7447` checks that HOST is among the listener's SANs.
#
# The CA is made once (DIR/ca.pem, DIR/ca.key) and reused on later runs, so cars can be added one
# at a time. Keys are written 0600. Keep ca.key off the cars and off the GPU box.
set -euo pipefail

dir=./certs
days=825  # The longest lifetime mainstream TLS clients accept for a leaf certificate.
sans=()
while getopts "d:s:h" opt; do
  case "$opt" in
    d) dir=$OPTARG ;;
    s) sans+=("$OPTARG") ;;
    h) sed -n '2,13p' "$0"; exit 0 ;;
    *) exit 2 ;;
  esac
done
shift $((OPTIND - 1))
if [ $# -eq 0 ]; then
  echo "usage: $0 [-d DIR] [-s SAN]... NAME..." >&2
  exit 2
fi

# Each name becomes a file name and a CN; the same rule as vehicle ids keeps both safe. Checked
# before anything is written, so a typo leaves no half-made CA behind.
for name in "$@"; do
  if [[ ! $name =~ ^[A-Za-z0-9_-]{1,64}$ ]]; then
    echo "name '$name' must be 1-64 characters of [A-Za-z0-9_-]" >&2
    exit 2
  fi
done

umask 077
mkdir -p "$dir"

if [ ! -f "$dir/ca.pem" ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/ca.key"
  openssl req -x509 -new -key "$dir/ca.key" -sha256 -days 3650 -subj "/CN=codriver private CA" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$dir/ca.pem"
  echo "made CA $dir/ca.pem"
fi

san_entry() {
  # rustls accepts an IP address only as an IP SAN, never as a DNS name.
  if [[ $1 =~ ^[0-9.]+$ || $1 == *:* ]]; then echo "IP:$1"; else echo "DNS:$1"; fi
}

for name in "$@"; do
  alt="DNS:$name"
  for san in "${sans[@]}"; do alt+=",$(san_entry "$san")"; done
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/$name.key"
  openssl req -new -key "$dir/$name.key" -subj "/CN=$name" -out "$dir/$name.csr"
  # Every identity both listens and connects somewhere, so each leaf may serve and be a client.
  openssl x509 -req -in "$dir/$name.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" \
    -CAcreateserial -sha256 -days "$days" -out "$dir/$name.pem" -extfile <(printf '%s\n' \
      "basicConstraints=critical,CA:FALSE" \
      "keyUsage=critical,digitalSignature" \
      "extendedKeyUsage=serverAuth,clientAuth" \
      "subjectAltName=$alt")
  rm "$dir/$name.csr"
  chmod 644 "$dir/$name.pem"
  echo "made $dir/$name.pem ($alt)"
done
chmod 644 "$dir/ca.pem"
