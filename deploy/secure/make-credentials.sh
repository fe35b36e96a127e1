#!/bin/sh
# Make real credentials for onwing's secure router: a password of its own for every user of
# deploy/secure/users.example.txt, and the configs that use them.
#
#   deploy/secure/make-credentials.sh OUT_DIR [USERS_FILE]
#
# USERS_FILE (default deploy/secure/users.example.txt) lists the users, one "user:..." a line;
# the passwords in it are ignored. Writes, readable by the owner only:
#   OUT_DIR/users.txt            user:password, one a line (the router's dictionary file)
#   OUT_DIR/router.json5         deploy/secure/router.json5 pointing at OUT_DIR/users.txt
#   OUT_DIR/clients/USER.json5   each user's client config, with its password: give each node
#                                (pack, executive, operator, viewer, tracker, a linked router)
#                                its own file and nothing else
# Run it from the repository root. Then:
#   onwing router --config OUT_DIR/router.json5
#   onwing sim --id r1 --zenoh-config OUT_DIR/clients/pack.json5
#   onwing remote --zenoh-config OUT_DIR/clients/operator-r1.json5 --id r1 status
set -eu
OUT=${1:?usage: make-credentials.sh OUT_DIR [USERS_FILE]}
USERS=${2:-deploy/secure/users.example.txt}
SECURE=$(dirname "$0")
umask 077
mkdir -p "$OUT/clients"
python3 - "$OUT" "$USERS" "$SECURE" <<'PY'
import os, re, secrets, sys
from pathlib import Path

out, users_file, secure = Path(sys.argv[1]).resolve(), Path(sys.argv[2]), Path(sys.argv[3])
users = [ln.split(":", 1)[0].strip() for ln in users_file.read_text().splitlines() if ":" in ln and ln.strip()]
if not users:
    sys.exit(f"make-credentials: {users_file} lists no users (one user:password a line)")
passwords = {u: secrets.token_urlsafe(18) for u in users}
(out / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
router = (secure / "router.json5").read_text()
router = router.replace("deploy/secure/users.example.txt", str(out / "users.txt"))
(out / "router.json5").write_text(router)
role_file = {"executive": "executive", "pack": "pack", "viewer": "viewer", "tracker": "tracker"}
for u, p in passwords.items():
    base = role_file.get(u, "operator" if u.startswith("operator") else None)
    if base is None:  # e.g. site-router: the credentials a linked router logs in with
        text = ("// the credentials another router uses to link to this one: put them under\n"
                "// transport/auth/usrpwd (user, password) in that router's config\n"
                f'{{ transport: {{ auth: {{ usrpwd: {{ user: "{u}", password: "{p}" }} }} }} }}\n')
    else:
        text = (secure / "clients" / f"{base}.json5").read_text()
        text = re.sub(r'usrpwd: \{ user: "[^"]*", password: "[^"]*" \}', f'usrpwd: {{ user: "{u}", password: "{p}" }}', text)
        text = text.replace("change the password (and the\n// router's dictionary file) before use", "made by make-credentials.sh")
    (out / "clients" / f"{u}.json5").write_text(text)
for f in [out / "users.txt", out / "router.json5", *sorted((out / "clients").iterdir())]:
    os.chmod(f, 0o600)
print(f"wrote {out}/users.txt ({len(users)} users), {out}/router.json5 and {out}/clients/<user>.json5")
PY
