"""Thin HTTP routes: parse, authorise, call a service, shape the response."""
