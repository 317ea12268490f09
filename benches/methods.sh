# Sourced by benches/heldout_depth.sh and heldout_fscore.sh: one NAME=WEIGHTS method argument
# into `name` and the predict flags `extra` (NAME= the built-in weights, NAME=plane-sweep the
# plane sweep, NAME=FILE a weights file).
parse_method() {
    name=${1%%=*}
    local w=${1#*=}
    case $w in
        "") extra=() ;;
        plane-sweep) extra=(--method plane-sweep) ;;
        *) extra=(--weights "$w") ;;
    esac
}
