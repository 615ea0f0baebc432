"""The router's users file and each role's password file (test_security.py, test_multihost.py)."""

from omni_hil.runtime import security


def write_credentials(d, sec, passwords: dict[str, str]) -> dict:
    """The router's users file and each role's password file in d; returns the config
    overrides that point at them."""
    (d / "users.txt").write_text("".join(f"{getattr(sec, r).user}:{passwords[r]}\n" for r in security.ROLES))
    for r in security.ROLES:
        (d / f"{r}.password").write_text(passwords[r] + "\n")
    return {"security.router.users_file": str(d / "users.txt"),
            **{f"security.{r}.password_file": str(d / f"{r}.password") for r in security.ROLES}}
