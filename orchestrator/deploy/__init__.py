"""Deployment: who listens where (layouts), host files, namespace test hosts, --secure credentials."""
