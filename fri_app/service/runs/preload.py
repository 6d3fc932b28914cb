"""Imported by the trial workers' fork server before it forks one (``ProcessExecutor``): the
server does once what each worker's first trial would otherwise do, its imports and its result
validator (``worker.warm_up``), and every worker it forks starts with them."""
from fri_app.service.runs.worker import warm_up

warm_up()
