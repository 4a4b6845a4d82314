"""FastAPI dependencies for the handlers: the running service and its parts (``Depends``, typed).

    def handler(service: ServiceDep, db: DatabaseDep) -> ...
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request
from pzdrig.service.jobs.runner import JobRunner
from pzdrig.service.runtime import Service
from pzdrig.service.storage.db import Database


def get_service(request: Request) -> Service:
    """The ``Service`` the app was created over (``create_app``)."""
    return request.app.state.service


ServiceDep = Annotated[Service, Depends(get_service)]


def get_db(service: ServiceDep) -> Database:
    return service.db


def get_jobs(service: ServiceDep) -> JobRunner:
    return service.jobs


DatabaseDep = Annotated[Database, Depends(get_db)]
JobsDep = Annotated[JobRunner, Depends(get_jobs)]
