from . import legacy as _legacy

globals().update({k: v for k, v in vars(_legacy).items() if not k.startswith("__")})
