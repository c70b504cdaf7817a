import warnings

warnings.filterwarnings("ignore", module="control")
