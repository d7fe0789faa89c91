"""The API gateway: the policy registry over REST, with a web page (see docs/api.md)."""
