"""Who may do what over Zenoh: mTLS certificates per identity and the router's access control.

Every process connects to the router over ``tls/`` with a certificate of its
own, issued by the deployment's CA (``tendril certs init``, ``tendril certs
issue``); its subject common name ``ROLE:NAME`` (``robot:tendril-1``) is what the
router's access control (``tendril certs acl``) matches. Anything a rule does
not allow is denied, and a client without a certificate of this CA cannot
connect at all. The roles, on the keys of docs/protocol.md:

- ``router``: the router's own certificate (listening side); no rules, it enforces them.
- ``robot`` NAME: only its own keys: puts ``tendril/NAME/camera`` and ``state``;
  receives ``tendril/NAME/cmd`` and ``link``; serves ``tendril/NAME/info`` and
  ``link`` (including the discovery query ``tendril/*/info``); asks its own info
  (``tendril health sim``).
- ``learner`` NAME: commands every robot (``tendril/*/cmd``), watches their
  ``camera`` and ``state``, asks ``tendril/*/info``; never touches a ``link``.
  Serves ``tendril/learner/jobs``, its own ``tendril/learner/NAME/jobs`` and
  ``tendril/learner/NAME/alive``, puts
  ``tendril/learner/runs/*/status``, receives ``.../cancel``, may hold the
  liveliness token ``tendril/learner/NAME``.
- ``gateway``: hands out runs (queries ``tendril/learner/jobs`` and each
  learner's ``tendril/learner/*/jobs``), cancels them
  (puts ``tendril/learner/runs/*/cancel``), follows ``.../status``, asks
  ``tendril/*/info``, watches learners' liveliness (``tendril/learner/*``).
- ``operator``: everything on ``tendril/**``: commands, links, jobs.
- ``observer``: watches only: ``tendril/*/camera``, ``tendril/*/state``,
  ``tendril/learner/runs/*/status``, asks ``tendril/*/info`` and
  ``tendril/learner/*/alive``, watches learners' liveliness; puts nothing, and
  cannot query a link (a query with a payload there changes it).

Robots and learners have rules per certificate, so robot ``tendril-1`` cannot
speak for ``tendril-2``; a process serving several robots needs a certificate
per robot, hence one ``tendril sim`` per robot under access control.

Modules: ``certs`` (CA, issuing, the TLS block of a Zenoh config, writing it
0600), ``acl`` (the access_control section), ``cli`` (the ``tendril certs``
commands). This package imports neither on its own, so ``tendril --help`` needs
no ``cryptography``.
"""
