#!/bin/sh
# Make a certificate authority and a router certificate for onwing's TLS endpoints.
#
#   deploy/secure/make-certs.sh [OUT_DIR] [ROUTER_NAME]
#
# OUT_DIR defaults to deploy/secure/tls, ROUTER_NAME (the host name or IP address clients
# use in their tls/ endpoint) to localhost. Writes:
#   ca.pem, ca-key.pem            the CA (keep ca-key.pem offline; give ca.pem to every client)
#   router.pem, router-key.pem    the router's certificate (signed by the CA) and its key
# The router's certificate names ROUTER_NAME, localhost and 127.0.0.1 as subject alternative
# names: a client checks that the name in its endpoint is one of them.
set -eu
OUT=${1:-deploy/secure/tls}
NAME=${2:-localhost}
DAYS=${DAYS:-825}
mkdir -p "$OUT"
umask 077
case "$NAME" in
  *[!0-9.]*) SAN="DNS:$NAME,DNS:localhost,IP:127.0.0.1" ;;
  *) SAN="IP:$NAME,DNS:localhost,IP:127.0.0.1" ;;
esac
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$DAYS" -subj "/CN=onwing-ca" \
  -keyout "$OUT/ca-key.pem" -out "$OUT/ca.pem" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$NAME" -keyout "$OUT/router-key.pem" -out "$OUT/router.csr" 2>/dev/null
printf 'subjectAltName=%s\nbasicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' "$SAN" > "$OUT/router.ext"
openssl x509 -req -in "$OUT/router.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca-key.pem" -CAcreateserial \
  -days "$DAYS" -extfile "$OUT/router.ext" -out "$OUT/router.pem" 2>/dev/null
rm -f "$OUT/router.csr" "$OUT/router.ext" "$OUT/ca.srl"
chmod 644 "$OUT/ca.pem" "$OUT/router.pem"
echo "wrote $OUT/ca.pem, $OUT/ca-key.pem, $OUT/router.pem, $OUT/router-key.pem (router name $NAME)"
