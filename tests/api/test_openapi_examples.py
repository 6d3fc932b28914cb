"""Every parameter and request body in the OpenAPI document carries an example (issue #18): what
/docs shows and fills in. A route added without one fails here, naming it."""
from fri_app.api.app import create_app


def _has_example(obj: dict, schemas: dict) -> bool:
    if not isinstance(obj, dict):
        return False
    if obj.get("example") is not None or obj.get("examples"):
        return True
    ref = obj.get("$ref")
    return bool(ref) and _has_example(schemas[ref.rsplit("/", 1)[-1]], schemas)


def test_every_parameter_and_body_has_an_example(tmp_path, settings_for):
    doc = create_app(settings_for(tmp_path)).openapi()
    schemas = doc.get("components", {}).get("schemas", {})
    missing, seen = [], 0
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for p in op.get("parameters", []):
                seen += 1
                if not (_has_example(p, schemas) or _has_example(p.get("schema", {}), schemas)):
                    missing.append(f"{method.upper()} {path}: {p['in']} parameter {p['name']}")
            for ct, media in (op.get("requestBody") or {}).get("content", {}).items():
                seen += 1
                if not (_has_example(media, schemas) or _has_example(media.get("schema", {}), schemas)):
                    missing.append(f"{method.upper()} {path}: {ct} body")
    assert seen > 50  # the walk found the API's parameters
    assert missing == []


def test_the_examples_are_valid_requests(tmp_path, settings_for):
    """Each parameter's example passes the parameter's own checks (a wrong example would
    teach a wrong request): checked with the schema FastAPI validates against."""
    import jsonschema

    doc = create_app(settings_for(tmp_path)).openapi()
    bad = []
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for p in op.get("parameters", []):
                for ex in (p.get("examples") or {}).values():
                    schema = {k: v for k, v in p.get("schema", {}).items() if k not in ("examples", "title")}
                    try:
                        jsonschema.validate(ex["value"], schema)
                    except jsonschema.ValidationError as exc:
                        bad.append(f"{method.upper()} {path} {p['name']}={ex['value']!r}: {exc.message}")
    assert bad == []
