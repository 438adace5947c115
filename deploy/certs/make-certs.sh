#!/usr/bin/env bash
# Make a private CA and one certificate per skyhold host/identity, for Zenoh TLS + mTLS.
#
# usage: deploy/certs/make-certs.sh OUTDIR [NAME[=SAN,SAN...]]...
#   NAME is the identity: the certificate's CN, which the router's access control
#   matches (cert_common_names). SANs are extra DNS names or IP addresses the peer
#   connects to (the name itself is always a DNS SAN). With no NAME the default set is
#     router=localhost,127.0.0.1  supervisor  bridge  vision  emulator
#   An existing OUTDIR/ca.pem + ca.key is reused, so hosts can be added later.
# Output: OUTDIR/ca.pem (give to every host), OUTDIR/ca.key (keep offline),
#         OUTDIR/NAME.pem + OUTDIR/NAME.key (give to host NAME only).
# Environment: DAYS (default 825), CA_CN (default "skyhold CA").
set -euo pipefail

if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
    sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 2
fi
OUT="$1"; shift
DAYS="${DAYS:-825}"
CA_CN="${CA_CN:-skyhold CA}"
if [ $# -eq 0 ]; then
    set -- "router=localhost,127.0.0.1" supervisor bridge vision emulator
fi
command -v openssl >/dev/null || { echo "make-certs: openssl is needed" >&2; exit 1; }
mkdir -p "$OUT"
umask 077

if [ ! -s "$OUT/ca.pem" ] || [ ! -s "$OUT/ca.key" ]; then
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/ca.key"
    openssl req -x509 -new -key "$OUT/ca.key" -sha256 -days "$DAYS" -subj "/CN=$CA_CN" \
        -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -addext "subjectKeyIdentifier=hash" -out "$OUT/ca.pem"
    echo "make-certs: new CA $OUT/ca.pem" >&2
fi

ip_re='^[0-9]+\.[0-9]+\.[0-9]+\.[0-9]+$|:'
for spec in "$@"; do
    name="${spec%%=*}"
    extra=""; [ "$spec" != "$name" ] && extra="${spec#*=}"
    case "$name" in ''|*[!A-Za-z0-9._-]*) echo "make-certs: bad name '$name'" >&2; exit 2;; esac
    san="DNS:$name"
    IFS=',' read -r -a alts <<<"$extra"
    for alt in "${alts[@]}"; do
        [ -z "$alt" ] && continue
        if [[ "$alt" =~ $ip_re ]]; then san="$san,IP:$alt"; else san="$san,DNS:$alt"; fi
    done
    ext="$(mktemp)"
    cat >"$ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=$san
subjectKeyIdentifier=hash
authorityKeyIdentifier=keyid
EXT
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/$name.key"
    openssl req -new -key "$OUT/$name.key" -subj "/CN=$name" -out "$OUT/$name.csr"
    openssl x509 -req -in "$OUT/$name.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca.key" \
        -CAcreateserial -days "$DAYS" -sha256 -extfile "$ext" -out "$OUT/$name.pem" 2>/dev/null
    rm -f "$ext" "$OUT/$name.csr"
    openssl verify -CAfile "$OUT/ca.pem" "$OUT/$name.pem" >/dev/null
    echo "make-certs: $OUT/$name.pem  CN=$name  SAN=$san" >&2
done
chmod 644 "$OUT"/*.pem
