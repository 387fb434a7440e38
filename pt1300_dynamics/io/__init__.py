"""Files in and out: CSV tables of joint columns and figures (matplotlib, imported when used)."""
