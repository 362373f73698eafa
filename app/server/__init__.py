"""The web server under the dashboard and the rig's page, and the one place viser's private API
is used (behind :func:`app.server.viser_api.require_supported_viser`): the Origin check
(``origin``), the wire guard (``wire_guard``), viser's upload toast (``upload_toast``) and the
two control hooks (``viser_api``)."""
