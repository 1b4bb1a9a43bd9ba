#!/bin/sh
# Makes the certificates of config/zenoh/tls-router.json5 and tls-client-<role>.json5
# with openssl: a CA, the router's certificate, and one client certificate per role
# (the certificate's common name is the role). ECDSA P-256 keys, PEM files.
#
#   sh config/zenoh/make-certs.sh DIR [ROUTER_NAME_OR_ADDRESS ...]
#
# DIR is created and must not exist yet (nothing is overwritten). The router's names
# default to `localhost 127.0.0.1 router` (`router` is its name in docker/compose.yaml);
# give the host names and addresses clients will connect to, e.g.
#   sh config/zenoh/make-certs.sh ~/zenarm-certs localhost 127.0.0.1 arm-router.lan 192.0.2.10
# Roles: ROLES="sim viewer" sh config/zenoh/make-certs.sh DIR ... (default: all seven).
# Validity: DAYS (default 365) for the router and the clients, CA_DAYS (default 3650).
#
# Afterwards DIR holds ca.pem and ca-key.pem (the CA: keep ca-key.pem OFFLINE, away from
# every machine that runs zenarm, since whoever has it can make any role), router.pem and
# router-key.pem (the router's), and <role>.pem and <role>-key.pem for each role. Give
# each machine ca.pem and only its own certificate and key; see config/zenoh/README.md.
set -eu

if [ $# -lt 1 ]; then
    echo "usage: $0 DIR [ROUTER_NAME_OR_ADDRESS ...]" >&2
    exit 2
fi
dir=$1
shift
if [ $# -eq 0 ]; then
    set -- localhost 127.0.0.1 router
fi
roles=${ROLES:-sim reactive optimizer operator obstacles goal viewer}
days=${DAYS:-365}
ca_days=${CA_DAYS:-3650}

if [ -e "$dir" ]; then
    echo "$dir exists: give a new folder (nothing is overwritten)" >&2
    exit 1
fi
mkdir -p "$dir"
chmod 700 "$dir"
cd "$dir"
umask 077

# subjectAltName entries for the router: IP:... for addresses, DNS:... for names.
san=""
for name in "$@"; do
    case $name in
        *:*) entry="IP:$name" ;;        # an IPv6 address
        *[!0-9.]*) entry="DNS:$name" ;; # a host name
        *) entry="IP:$name" ;;          # an IPv4 address
    esac
    san="${san:+$san,}$entry"
done

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1"; }

# The CA.
key ca-key.pem
openssl req -x509 -new -key ca-key.pem -sha256 -days "$ca_days" -subj "/CN=zenarm CA" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out ca.pem

# sign NAME CN EXTENSIONS: NAME-key.pem and NAME.pem, signed by the CA.
sign() {
    key "$1-key.pem"
    openssl req -new -key "$1-key.pem" -subj "/CN=$2" -out "$1.csr"
    printf '%s\n' "$3" >"$1.ext"
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial \
        -sha256 -days "$days" -extfile "$1.ext" -out "$1.pem"
    rm -f "$1.csr" "$1.ext"
}

sign router router "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth
subjectAltName=$san"
for role in $roles; do
    sign "$role" "$role" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
done
rm -f ca.srl
# Certificates are public; keys stay readable by their owner only.
chmod 644 ./*.pem
chmod 600 ./*-key.pem
echo "certificates in $dir: ca.pem, router.pem ($san), $(echo "$roles" | sed 's/\([^ ]*\)/\1.pem/g')"
