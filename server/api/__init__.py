"""The REST API under ``/api``: one router per resource, schemas, dependencies, error mapping."""
