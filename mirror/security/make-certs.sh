#!/usr/bin/env bash
# Makes the mirror's certificate authority, one certificate per studio and the logins, in
# ./certs (or $CERTS): `./make-certs.sh studio-a.example.org` where the argument is the host
# name (or IP address) studio B connects to; more names or addresses may follow.
#
# certs/ca.key stays with whoever signs certificates; each studio gets ca.pem and its own
# studio-X.pem / studio-X.key; users.txt (logins with fresh random passwords) goes to studio A,
# and each other studio gets its own line's password. Nothing here is to be committed.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 HOST_OR_IP [MORE...]" >&2; exit 2; }
dir=${CERTS:-certs}
mkdir -p "$dir"
cd "$dir"
umask 077

san=""
for h in "$@"; do
  if [[ $h =~ ^[0-9.]+$ || $h == *:* ]]; then san+="IP:$h,"; else san+="DNS:$h,"; fi
done
san=${san%,}

# The CA (EC P-256, ten years).
openssl req -x509 -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
  -keyout ca.key -out ca.pem -days 3650 -subj "/CN=meshtwin mirror CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"

: > users.txt
for studio in studio-a studio-b; do
  # The common name is the studio's name: the access-control subjects match it.
  openssl req -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
    -keyout "$studio.key" -out "$studio.csr" -subj "/CN=$studio"
  openssl x509 -req -in "$studio.csr" -CA ca.pem -CAkey ca.key -CAcreateserial \
    -out "$studio.pem" -days 825 -extfile <(printf '%s\n' \
      "basicConstraints=critical,CA:FALSE" \
      "keyUsage=critical,digitalSignature" \
      "extendedKeyUsage=serverAuth,clientAuth" \
      "subjectAltName=$san")
  rm "$studio.csr"
  echo "$studio:$(openssl rand -hex 16)" >> users.txt
done
echo "made in $PWD: ca.pem ca.key studio-a.{pem,key} studio-b.{pem,key} users.txt" >&2
