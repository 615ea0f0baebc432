# secure.yaml with mutual TLS on every link: the traffic is encrypted, and each process
# proves who it is with a certificate signed by security.ca_file whose common name is its
# user (docs/security.md). The file names are relative: with systemd they come in as
# credentials ($CREDENTIALS_DIRECTORY).
extends: secure.yaml

transport:
  daemon:
    connect: ["tls/127.0.0.1:7449"]
  device:
    connect: ["tls/127.0.0.1:7449"]

security:
  tls: true
  router:
    listen: ["tls/127.0.0.1:7449"]
