"""The operator's shell: `shark-runtime` (cli), the live status display and E-stop key (status), the RF
keys and bus certificates (security).

Imports: every other runtime sub-package and every lower package.
"""
