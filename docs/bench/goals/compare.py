import csv,sys
def load(f):
    r=list(csv.reader(open(f)))
    return r[0],[[float(x) for x in row] for row in r[1:]]
h,a=load(sys.argv[1]); h2,b=load(sys.argv[2])
for k in range(1,len(h)):
    peak=max(abs(r[k]) for r in b)
    err=max(abs(x[k]-y[k]) for x,y in zip(a,b))
    print(sys.argv[1], h[k],'peak %.4g'%peak,'err/peak %.2e'%(err/peak if peak else err))
